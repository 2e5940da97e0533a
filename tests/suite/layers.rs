//! The layers of `src/irl/`, each of which may import only itself and the layers to its
//! left:
//!
//! `protocol/` (the data every method reads) → `method.rs` (the trait) → `learned_reward.rs`
//! → `methods/<m>/` (one folder per method) → `config.rs` → `registry.rs` → `eval/` →
//! `run/` → `inspect/`.
//!
//! Besides, a method imports no other method (`methods/X` never `methods/Y`: what two
//! methods share goes into `protocol/` or `method.rs`), and nothing under `src/irl/`
//! imports `crate::report`, `crate::cli` or `crate::sweep`. Every file under `src/irl/`
//! belongs to a layer, except `src/irl/mod.rs`; a folder's `mod.rs` (or the `x.rs` beside a
//! folder `x/`) belongs to that folder's layer.
//!
//! An import is any path that starts at `crate::`, `super::` or `self::`, anywhere in a
//! line outside comments and string literals (`use` lines, `use` groups such as
//! `use crate::irl::{run, eval::x}` over several lines, fully qualified paths in code);
//! `super::` counts from the file's own module.

use std::path::Path;

/// The layers, left to right.
const LAYERS: [&str; 9] = [
    "protocol",
    "method",
    "learned_reward",
    "methods",
    "config",
    "registry",
    "eval",
    "run",
    "inspect",
];

/// Crate modules nothing under `src/irl/` may import.
const OUTSIDE: [&str; 3] = ["report", "cli", "sweep"];

/// Where a module of `irl` sits: its layer (an index into [`LAYERS`]) and, under
/// `methods/`, its method.
#[derive(Debug, PartialEq)]
struct Place {
    layer: usize,
    method: Option<String>,
}

/// The place of the `irl` module path `segments` (after `irl`), `None` outside every layer.
fn place(segments: &[String]) -> Option<Place> {
    let layer = LAYERS
        .iter()
        .position(|l| Some(*l) == segments.first().map(|s| s.as_str()))?;
    let method = (LAYERS[layer] == "methods")
        .then(|| segments.get(1).cloned())
        .flatten();
    Some(Place { layer, method })
}

/// The module path of a file under `src/` (`src/irl/methods/sfm/mod.rs` →
/// `irl::methods::sfm`, `src/irl/eval.rs` → `irl::eval`).
fn module_of(path: &str) -> Vec<String> {
    let rel = path.strip_prefix("src/").unwrap_or(path);
    let rel = rel.strip_suffix(".rs").unwrap_or(rel);
    let mut segments: Vec<String> = rel.split('/').map(str::to_string).collect();
    if segments.last().is_some_and(|s| s == "mod" || s == "lib") {
        segments.pop();
    }
    segments
}

/// The code of a Rust file with comments and string and char literals blanked to spaces, line
/// breaks kept (so byte offsets give the same line numbers).
fn code_only(text: &str) -> String {
    let chars: Vec<char> = text.chars().collect();
    let mut out = String::with_capacity(text.len());
    let blank = |c: char| if c == '\n' { '\n' } else { ' ' };
    let mut i = 0;
    while i < chars.len() {
        let c = chars[i];
        let next = chars.get(i + 1).copied();
        if c == '/' && next == Some('/') {
            while i < chars.len() && chars[i] != '\n' {
                out.push(' ');
                i += 1;
            }
        } else if c == '/' && next == Some('*') {
            let mut depth = 0;
            while i < chars.len() {
                if chars[i] == '/' && chars.get(i + 1) == Some(&'*') {
                    depth += 1;
                    out.push_str("  ");
                    i += 2;
                } else if chars[i] == '*' && chars.get(i + 1) == Some(&'/') {
                    depth -= 1;
                    out.push_str("  ");
                    i += 2;
                    if depth == 0 {
                        break;
                    }
                } else {
                    out.push(blank(chars[i]));
                    i += 1;
                }
            }
        } else if c == 'r'
            && matches!(next, Some('"') | Some('#'))
            && (i == 0 || !is_ident(chars[i - 1]))
        {
            // a raw string r"…" or r#"…"#
            let mut j = i + 1;
            let mut hashes = 0;
            while chars.get(j) == Some(&'#') {
                hashes += 1;
                j += 1;
            }
            if chars.get(j) != Some(&'"') {
                out.push(c);
                i += 1;
                continue;
            }
            j += 1;
            loop {
                if j >= chars.len() {
                    break;
                }
                if chars[j] == '"' && (1..=hashes).all(|h| chars.get(j + h) == Some(&'#')) {
                    j += 1 + hashes;
                    break;
                }
                j += 1;
            }
            for &ch in &chars[i..j.min(chars.len())] {
                out.push(blank(ch));
            }
            i = j;
        } else if c == '"' {
            out.push(' ');
            i += 1;
            while i < chars.len() && chars[i] != '"' {
                if chars[i] == '\\' {
                    out.push(' ');
                    i += 1;
                }
                if i < chars.len() {
                    out.push(blank(chars[i]));
                    i += 1;
                }
            }
            out.push(' ');
            i += 1;
        } else if c == '\'' {
            // a char literal ('x', '\n', '\u{..}') or a lifetime ('a)
            let close = if next == Some('\\') {
                (i + 2..chars.len()).find(|&j| chars[j] == '\'')
            } else if chars.get(i + 2) == Some(&'\'') {
                Some(i + 2)
            } else {
                None
            };
            match close {
                Some(j) => {
                    for _ in i..=j {
                        out.push(' ');
                    }
                    i = j + 1;
                }
                None => {
                    out.push(c);
                    i += 1;
                }
            }
        } else {
            out.push(c);
            i += 1;
        }
    }
    out
}

fn is_ident(c: char) -> bool {
    c.is_alphanumeric() || c == '_'
}

/// A path the file names: its segments as written, the line of its first segment and the
/// inline modules (`mod tests { … }`) it stands in.
#[derive(Debug)]
struct Named {
    segments: Vec<String>,
    line: usize,
    inline: Vec<String>,
}

/// Every path starting at `crate`, `super` or `self` in `code` (see [`code_only`]), with
/// `use` groups expanded into one path per leaf.
fn paths(code: &str) -> Vec<Named> {
    let chars: Vec<char> = code.chars().collect();
    let mut line_of = Vec::with_capacity(chars.len() + 1);
    let mut line = 1;
    for &c in &chars {
        line_of.push(line);
        if c == '\n' {
            line += 1;
        }
    }
    line_of.push(line);
    let mut found = Vec::new();
    // the inline modules open at `i`, each with the brace depth inside it
    let mut inline: Vec<(String, usize)> = Vec::new();
    let mut depth = 0;
    let mut i = 0;
    while i < chars.len() {
        if is_ident(chars[i]) && (i == 0 || !(is_ident(chars[i - 1]) || chars[i - 1] == ':')) {
            let (word, end) = ident_at(&chars, i);
            let after = skip_ws(&chars, end);
            if matches!(word.as_str(), "crate" | "super" | "self")
                && after + 1 < chars.len()
                && chars[after] == ':'
                && chars[after + 1] == ':'
            {
                let from = found.len();
                let end = tree(&chars, &line_of, i, Vec::new(), &mut found);
                for named in &mut found[from..] {
                    named.inline = inline.iter().map(|(m, _)| m.clone()).collect();
                }
                i = end.max(i + 1);
                continue;
            }
            if word == "mod" && after < chars.len() && is_ident(chars[after]) {
                let (name, name_end) = ident_at(&chars, after);
                let open = skip_ws(&chars, name_end);
                if chars.get(open) == Some(&'{') {
                    depth += 1;
                    inline.push((name, depth));
                    i = open + 1;
                    continue;
                }
            }
            i = end;
        } else {
            match chars[i] {
                '{' => depth += 1,
                '}' => {
                    if inline.last().is_some_and(|(_, d)| *d == depth) {
                        inline.pop();
                    }
                    depth -= 1;
                }
                _ => {}
            }
            i += 1;
        }
    }
    found
}

fn ident_at(chars: &[char], i: usize) -> (String, usize) {
    let mut j = i;
    while j < chars.len() && is_ident(chars[j]) {
        j += 1;
    }
    (chars[i..j].iter().collect(), j)
}

fn skip_ws(chars: &[char], mut i: usize) -> usize {
    while i < chars.len() && chars[i].is_whitespace() {
        i += 1;
    }
    i
}

/// Parses one use-tree at `i` (segments `a::b::…`, then optionally `::{tree, …}` or `::*`),
/// prefixed by `prefix`, pushing each leaf; returns the index after it.
fn tree(
    chars: &[char],
    line_of: &[usize],
    i: usize,
    prefix: Vec<String>,
    found: &mut Vec<Named>,
) -> usize {
    let mut segments = prefix;
    let start = skip_ws(chars, i);
    let mut i = start;
    loop {
        i = skip_ws(chars, i);
        if i < chars.len() && chars[i] == '{' {
            i += 1;
            loop {
                i = skip_ws(chars, i);
                if i >= chars.len() {
                    return i;
                }
                match chars[i] {
                    '}' => return i + 1,
                    ',' => i += 1,
                    _ => {
                        let before = i;
                        i = tree(chars, line_of, i, segments.clone(), found);
                        if i == before {
                            // not a path (e.g. a stray token): step over it
                            i += 1;
                        }
                    }
                }
            }
        }
        if i < chars.len() && chars[i] == '*' {
            break;
        }
        if i >= chars.len() || !is_ident(chars[i]) {
            break;
        }
        let (word, end) = ident_at(chars, i);
        if word == "self" && !segments.is_empty() {
            // `a::{self, …}`: the module a itself
            i = end;
            break;
        }
        segments.push(word);
        i = skip_ws(chars, end);
        if i + 1 < chars.len() && chars[i] == ':' && chars[i + 1] == ':' {
            i += 2;
        } else {
            break;
        }
    }
    // a rename: `a::b as c`
    let j = skip_ws(chars, i);
    if j < chars.len() && is_ident(chars[j]) && ident_at(chars, j).0 == "as" {
        let k = skip_ws(chars, j + 2);
        if k < chars.len() && is_ident(chars[k]) {
            i = ident_at(chars, k).1;
        }
    }
    if i > start && !segments.is_empty() {
        found.push(Named {
            segments,
            line: line_of[start.min(line_of.len() - 1)],
            inline: Vec::new(),
        });
    }
    i
}

/// The crate-absolute module path `segments` names from the module `module` (resolving
/// `crate`, `self` and `super`); `None` when it climbs above the crate.
fn absolute(module: &[String], segments: &[String]) -> Option<Vec<String>> {
    let mut at: Vec<String> = module.to_vec();
    let mut rest = segments;
    match rest.first().map(|s| s.as_str()) {
        Some("crate") => {
            at.clear();
            rest = &rest[1..];
        }
        Some("self") => rest = &rest[1..],
        _ => {}
    }
    while rest.first().is_some_and(|s| s == "super") {
        at.pop()?;
        rest = &rest[1..];
    }
    at.extend(rest.iter().cloned());
    Some(at)
}

/// Every forbidden import of the file `path` (relative to the crate root, e.g.
/// `src/irl/run/mod.rs`) with the contents `text`, as `path:line: what`; and one entry when
/// the file itself is in no layer. Empty for files outside `src/irl/` and for
/// `src/irl/mod.rs`.
fn violations(path: &str, text: &str) -> Vec<String> {
    let module = module_of(path);
    if module.first().map(|s| s.as_str()) != Some("irl") || module.len() == 1 {
        return Vec::new();
    }
    let Some(own) = place(&module[1..]) else {
        return vec![format!(
            "{path}:1: in no layer of src/irl ({})",
            LAYERS.join(", ")
        )];
    };
    let mut out = Vec::new();
    for named in paths(&code_only(text)) {
        let here: Vec<String> = module.iter().chain(&named.inline).cloned().collect();
        let Some(target) = absolute(&here, &named.segments) else {
            continue;
        };
        let what = named.segments.join("::");
        let at = format!("{path}:{}", named.line);
        match target.first().map(|s| s.as_str()) {
            Some(top) if OUTSIDE.contains(&top) => {
                out.push(format!("{at}: `{what}`: src/irl imports no crate::{top}"))
            }
            Some("irl") if target.len() > 1 => match place(&target[1..]) {
                None => out.push(format!("{at}: `{what}`: irl::{} is in no layer", target[1])),
                Some(theirs) if theirs.layer > own.layer => out.push(format!(
                    "{at}: `{what}`: {} may not import {} (a layer to its right)",
                    LAYERS[own.layer], LAYERS[theirs.layer]
                )),
                Some(theirs) => {
                    if let (Some(mine), Some(other)) = (&own.method, &theirs.method) {
                        if mine != other {
                            out.push(format!(
                                "{at}: `{what}`: methods/{mine} may not import methods/{other}"
                            ));
                        }
                    }
                }
            },
            _ => {}
        }
    }
    out
}

/// Every `.rs` file under `dir`, sorted.
fn rust_files(dir: &Path, out: &mut Vec<std::path::PathBuf>) {
    let mut entries: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    entries.sort();
    for p in entries {
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|e| e == "rs") {
            out.push(p);
        }
    }
}

#[test]
fn src_irl_imports_follow_the_layers() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut files = Vec::new();
    rust_files(&root.join("src/irl"), &mut files);
    assert!(files.len() > 1, "no files under src/irl");
    let mut all = Vec::new();
    for f in &files {
        let rel = f
            .strip_prefix(root)
            .unwrap()
            .to_string_lossy()
            .replace('\\', "/");
        all.extend(violations(&rel, &std::fs::read_to_string(f).unwrap()));
    }
    assert!(
        all.is_empty(),
        "{} forbidden imports or unlayered files in src/irl:\n{}",
        all.len(),
        all.join("\n")
    );
}

#[test]
fn the_checker_names_each_forbidden_import_with_its_line() {
    let text = "\
//! A method that reaches too far: `crate::irl::run` in a comment does not count.
use crate::engine::Backend;
use super::config::CAirlConfig;
use super::super::super::protocol::ExpertPool;
use crate::irl::{
    method::Method,
    run::{Quiet, RunSpec},
    eval::score,
};
use super::super::sfm::features;

fn f() {
    let s = \"crate::irl::inspect::x\"; // a string: not an import
    let c = crate::irl::config::TrainConfig::default();
    let r = crate::report::tables();
    let m = crate::irl::methods::c_airl::model::Disc::new();
}
";
    let found = violations("src/irl/methods/c_airl/model.rs", text);
    let lines: Vec<&str> = found
        .iter()
        .map(|v| {
            let rest = v.strip_prefix("src/irl/methods/c_airl/model.rs:").unwrap();
            &rest[..rest.find(':').unwrap()]
        })
        .collect();
    // run twice on line 7 (Quiet, RunSpec), eval on 8, the sibling sfm on 10, the shared
    // config on 14, report on 15; the own config (3), protocol (4), method (6) and own
    // model (16) are allowed
    assert_eq!(lines, ["7", "7", "8", "10", "14", "15"], "{found:#?}");
    assert!(
        found[3].contains("methods/c_airl may not import methods/sfm"),
        "{found:#?}"
    );
    assert!(found[5].contains("crate::report"), "{found:#?}");

    // the layers below, each against the one to its right
    let cases = [
        (
            "src/irl/protocol/expert_data.rs",
            "use crate::irl::method::Method;",
        ),
        ("src/irl/method.rs", "use crate::irl::methods::sfm;"),
        ("src/irl/config.rs", "use super::registry::Entry;"),
        ("src/irl/registry.rs", "use crate::irl::eval::x;"),
        ("src/irl/eval/mod.rs", "use super::run::RunSpec;"),
        ("src/irl/eval/probe.rs", "use super::super::run::RunSpec;"),
        ("src/irl/run/mod.rs", "fn f() { crate::irl::inspect::go() }"),
        ("src/irl/inspect/mod.rs", "use crate::sweep::Grid;"),
        (
            "src/irl/protocol/mod.rs",
            "use crate::irl::learned_reward::R;",
        ),
        // `super` from an inline module climbs from that module, and after it from the file's
        (
            "src/irl/eval/mod.rs",
            "mod tests { use super::super::run::x; }",
        ),
        (
            "src/irl/eval/probe.rs",
            "mod tests {\n    use super::x;\n}\nuse super::super::run::y;",
        ),
    ];
    for (path, text) in cases {
        let found = violations(path, text);
        assert_eq!(found.len(), 1, "{path}: {text}: {found:?}");
        let line = text.lines().count();
        assert!(
            found[0].starts_with(&format!("{path}:{line}: ")),
            "{found:?}"
        );
    }
    // ... and what is allowed
    for (path, line) in [
        (
            "src/irl/inspect/mod.rs",
            "use crate::irl::{run::x, eval::y, protocol::z};",
        ),
        (
            "src/irl/run/mod.rs",
            "use super::eval::{probe as eval_probe, scores as run_scores};",
        ),
        (
            "src/irl/methods/sfm/mod.rs",
            "use self::learner::L; use super::super::method::M;",
        ),
        (
            "src/irl/methods/mod.rs",
            "pub use self::sfm::Sfm; pub use self::c_airl::CAirl;",
        ),
        (
            "src/irl/run/mod.rs",
            "use crate::irl::registry::lookup; use crate::data::x;",
        ),
        ("src/irl/mod.rs", "use crate::report::x;"),
    ] {
        assert_eq!(
            violations(path, line),
            Vec::<String>::new(),
            "{path}: {line}"
        );
    }
    // one path per leaf of a group, renames dropped
    let named = paths(&code_only(
        "use super::probe::{markdown as probe_markdown, probe};\nuse crate::{irl::{self, run}, x};",
    ));
    let leaves: Vec<String> = named.iter().map(|n| n.segments.join("::")).collect();
    assert_eq!(
        leaves,
        [
            "super::probe::markdown",
            "super::probe::probe",
            "crate::irl",
            "crate::irl::run",
            "crate::x"
        ]
    );
    // a file in no layer, and an import of a module in no layer
    assert_eq!(
        violations("src/irl/hindsight.rs", "use crate::engine::x;").len(),
        1
    );
    let found = violations("src/irl/run/mod.rs", "use crate::irl::hindsight::x;");
    assert!(
        found.len() == 1 && found[0].contains("in no layer"),
        "{found:?}"
    );
}
