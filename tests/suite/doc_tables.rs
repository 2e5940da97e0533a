//! The tables of README.md and docs/**/*.md that sit in `report` blocks are the ones
//! `contrairl-gpu report --fill` makes from the run records the blocks name: a figure copied
//! by hand, or records changed without the document, fail here.

use std::path::{Path, PathBuf};

use contrairl_gpu::report::fill::fill_text;

fn markdown_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            markdown_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "md") {
            out.push(p);
        }
    }
}

#[test]
fn every_report_block_of_the_docs_matches_its_records() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut files = vec![root.join("README.md")];
    markdown_files(&root.join("docs"), &mut files);
    let mut blocks = 0;
    for f in files {
        let text = std::fs::read_to_string(&f).unwrap();
        if !text.contains("<!-- report:") {
            continue;
        }
        let (filled, changed) =
            fill_text(&text, root).unwrap_or_else(|e| panic!("{}: {e:#}", f.display()));
        assert!(
            changed.is_empty(),
            "{}: the report blocks of lines {changed:?} differ from their records; run `contrairl-gpu report --fill {}`",
            f.display(),
            f.strip_prefix(root).unwrap().display()
        );
        assert_eq!(filled, text);
        blocks += text.matches("<!-- report:").count();
    }
    assert!(
        blocks >= 3,
        "the results tables are report blocks ({blocks} found)"
    );
}
