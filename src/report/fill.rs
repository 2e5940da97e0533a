//! `report --fill DOC`: the tables of a markdown file regenerated from run directories, so a
//! document's figures are the ones a `report` over the named runs gives. A block is
//!
//! ```text
//! <!-- report: PATH [PATH …] | KIND [ARG …] -->
//! (the generated table and its provenance line; replaced on every fill)
//! <!-- end report -->
//! ```
//!
//! PATHs are run directories or directories holding them (relative to the working
//! directory of `report --fill`; to `base` in [`fill_text`]), read as `report` reads them. KIND is one of [`KINDS`]. `--check` compares
//! instead of writing: a block that differs is an error naming it.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use super::groups::group;
use super::{provenance, read_runs, sensitivity, table, timings};

const START: &str = "<!-- report:";
const END: &str = "<!-- end report -->";

/// The kinds of block, with their arguments.
pub const KINDS: &str = "`table-1` (target contexts per method and env, oracle-normalised), `env ENV` (the env's table: both normalisations, r, seeds, budget), `sensitivity ENV KEY` (target score against run.label_noise or run.target_fraction), `time` (seconds per epoch per group)";

/// What one block shows.
#[derive(Clone, Debug, PartialEq)]
enum Kind {
    Table1,
    Env(String),
    Sensitivity(String, String),
    Time,
}

/// One block of a document: where its marker is, what it reads, what it shows.
#[derive(Clone, Debug, PartialEq)]
struct Block {
    /// 1-based line of its start marker.
    line: usize,
    marker: String,
    paths: Vec<PathBuf>,
    kind: Kind,
    /// The lines between the markers, as the document has them.
    body: String,
}

fn parse_marker(marker: &str, line: usize) -> anyhow::Result<(Vec<PathBuf>, Kind)> {
    let inner = marker
        .strip_prefix(START)
        .and_then(|m| m.strip_suffix("-->"))
        .ok_or_else(|| {
            anyhow::anyhow!("line {line}: a report block starts `{START} PATH … | KIND … -->`")
        })?;
    let (paths, kind) = inner.split_once('|').ok_or_else(|| {
        anyhow::anyhow!("line {line}: `{marker}` has no `| KIND`; kinds: {KINDS}")
    })?;
    let paths: Vec<PathBuf> = paths.split_whitespace().map(PathBuf::from).collect();
    anyhow::ensure!(
        !paths.is_empty(),
        "line {line}: `{marker}` names no run directory before `|`"
    );
    let words: Vec<&str> = kind.split_whitespace().collect();
    let kind = match words.as_slice() {
        ["table-1"] => Kind::Table1,
        ["env", env] => Kind::Env(env.to_string()),
        ["sensitivity", env, key] => Kind::Sensitivity(env.to_string(), key.to_string()),
        ["time"] => Kind::Time,
        _ => anyhow::bail!(
            "line {line}: `{}` is not a block kind; kinds: {KINDS}",
            kind.trim()
        ),
    };
    Ok((paths, kind))
}

/// The blocks of `doc`, and the text around them (`doc` = out[0] + block 0 + out[1] + …).
fn split(doc: &str) -> anyhow::Result<(Vec<String>, Vec<Block>)> {
    let mut around = vec![String::new()];
    let mut blocks: Vec<Block> = Vec::new();
    let mut open: Option<Block> = None;
    for (i, l) in doc.split_inclusive('\n').enumerate() {
        let t = l.trim();
        match open.as_mut() {
            None if t.starts_with(START) => {
                let (paths, kind) = parse_marker(t, i + 1)?;
                around.last_mut().expect("one").push_str(l);
                open = Some(Block {
                    line: i + 1,
                    marker: t.to_string(),
                    paths,
                    kind,
                    body: String::new(),
                });
            }
            None if t == END => anyhow::bail!("line {}: `{END}` without a block before it", i + 1),
            None => around.last_mut().expect("one").push_str(l),
            Some(b) if t.starts_with(START) => anyhow::bail!(
                "line {}: a report block starts inside the block of line {} (close it with `{END}`)",
                i + 1,
                b.line
            ),
            Some(_) if t == END => {
                blocks.push(open.take().expect("open"));
                around.push(l.to_string());
            }
            Some(b) => b.body.push_str(l),
        }
    }
    if let Some(b) = open {
        anyhow::bail!(
            "line {}: the report block is not closed with `{END}`",
            b.line
        );
    }
    Ok((around, blocks))
}

/// The body of a block: its table and the provenance line of the runs it read.
fn render(paths: &[PathBuf], kind: &Kind) -> anyhow::Result<String> {
    let (runs, _) = read_runs(paths, false)?;
    let (groups, _) = group(&runs);
    let has_env = |env: &str| -> anyhow::Result<()> {
        let envs = super::groups::envs(&groups);
        anyhow::ensure!(
            envs.contains(&env),
            "no run of env `{env}` in these directories (their envs: {})",
            envs.join(", ")
        );
        Ok(())
    };
    let mut md = match kind {
        Kind::Table1 => table::matrix(&runs, &groups),
        Kind::Env(env) => {
            has_env(env)?;
            table::env_table(&runs, &groups, env)
        }
        Kind::Sensitivity(env, key) => {
            has_env(env)?;
            let all = sensitivity::sensitivities(&runs, &groups);
            let s = all
                .iter()
                .find(|s| s.env == *env && s.key == key)
                .ok_or_else(|| {
                    let swept: Vec<&str> = sensitivity::SWEPT.iter().map(|(k, _)| *k).collect();
                    anyhow::anyhow!(
                        "no series along `{key}` in {env}: it needs groups equal but for that key, at two values or more (keys: {})",
                        swept.join(", ")
                    )
                })?;
            sensitivity::markdown(s, &groups)
        }
        Kind::Time => {
            let times = timings::group_times(&runs, &groups)?;
            anyhow::ensure!(!times.is_empty(), "no run here has a timings.csv");
            timings::cost_markdown(&times, &groups)
        }
    };
    if !md.ends_with('\n') {
        md.push('\n');
    }
    let _ = writeln!(md, "\n{}", provenance::line(&runs));
    Ok(md)
}

/// `doc` with every block's body regenerated, its relative paths read from `base`; the
/// blocks whose body changed (their lines).
pub fn fill_text(doc: &str, base: &Path) -> anyhow::Result<(String, Vec<usize>)> {
    let (around, blocks) = split(doc)?;
    let mut out = around[0].clone();
    let mut changed = Vec::new();
    for (b, after) in blocks.iter().zip(&around[1..]) {
        let paths: Vec<PathBuf> = b.paths.iter().map(|p| base.join(p)).collect();
        let body = render(&paths, &b.kind).map_err(|e| {
            e.context(format!(
                "the report block of line {} (`{}`)",
                b.line, b.marker
            ))
        })?;
        if body != b.body {
            changed.push(b.line);
        }
        out.push_str(&body);
        out.push_str(after);
    }
    Ok((out, changed))
}

/// Fills the blocks of the file `doc` in place (`check`: only compares). Returns how many
/// blocks it holds; with `check`, a block that would change is an error.
pub fn fill(doc: &Path, check: bool) -> anyhow::Result<usize> {
    let text = std::fs::read_to_string(doc)
        .map_err(|e| anyhow::anyhow!("cannot read {}: {e}", doc.display()))?;
    let (filled, changed) =
        fill_text(&text, Path::new("")).map_err(|e| e.context(doc.display().to_string()))?;
    let blocks = split(&text)?.1.len();
    if check {
        anyhow::ensure!(
            changed.is_empty(),
            "{}: the report blocks of lines {} differ from what their run directories give; run `contrairl-gpu report --fill {}` and review the diff",
            doc.display(),
            changed.iter().map(|l| l.to_string()).collect::<Vec<_>>().join(", "),
            doc.display()
        );
    } else if filled != text {
        crate::data::write_atomic(doc, filled.as_bytes())?;
    }
    Ok(blocks)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn markers_parse_into_paths_and_a_kind() {
        let (p, k) = parse_marker(
            "<!-- report: a/b c | sensitivity halfcheetah run.target_fraction -->",
            3,
        )
        .unwrap();
        assert_eq!(p, vec![PathBuf::from("a/b"), PathBuf::from("c")]);
        assert_eq!(
            k,
            Kind::Sensitivity("halfcheetah".into(), "run.target_fraction".into())
        );
        assert_eq!(
            parse_marker("<!-- report: a | table-1 -->", 1).unwrap().1,
            Kind::Table1
        );
        let e = parse_marker("<!-- report: a | tabel -->", 7)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("line 7") && e.contains("not a block kind") && e.contains("table-1"),
            "{e}"
        );
        let e = parse_marker("<!-- report: a -->", 2)
            .unwrap_err()
            .to_string();
        assert!(e.contains("no `| KIND`"), "{e}");
        let e = parse_marker("<!-- report: | time -->", 2)
            .unwrap_err()
            .to_string();
        assert!(e.contains("names no run directory"), "{e}");
    }

    #[test]
    fn blocks_split_from_the_text_around_them_and_bad_nesting_is_refused() {
        let doc = "# T\n\n<!-- report: r | time -->\nold\ntable\n<!-- end report -->\ntail\n";
        let (around, blocks) = split(doc).unwrap();
        assert_eq!(blocks.len(), 1);
        assert_eq!(blocks[0].line, 3);
        assert_eq!(blocks[0].body, "old\ntable\n");
        assert_eq!(
            around,
            vec![
                "# T\n\n<!-- report: r | time -->\n".to_string(),
                "<!-- end report -->\ntail\n".to_string()
            ]
        );
        let unclosed = split("<!-- report: r | time -->\nx\n")
            .unwrap_err()
            .to_string();
        assert!(
            unclosed.contains("line 1") && unclosed.contains("not closed"),
            "{unclosed}"
        );
        let nested = split("<!-- report: r | time -->\n<!-- report: r | time -->\n")
            .unwrap_err()
            .to_string();
        assert!(
            nested.contains("line 2") && nested.contains("inside the block of line 1"),
            "{nested}"
        );
        let stray = split("x\n<!-- end report -->\n").unwrap_err().to_string();
        assert!(
            stray.contains("line 2") && stray.contains("without a block"),
            "{stray}"
        );
    }

    #[test]
    fn a_document_without_blocks_fills_to_itself() {
        let doc = "# Nothing to fill\n\nplain text\n";
        assert_eq!(
            fill_text(doc, Path::new("")).unwrap(),
            (doc.to_string(), vec![])
        );
    }
}
