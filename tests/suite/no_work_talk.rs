//! The project's text speaks of the software, never of how its work was organised: no work
//! periods ("session" and a number), no ticket numbers ("issue" and a number or `[n/m]`), no
//! files beside the project that a user's clone lacks, no paths of one machine. Scanned:
//! README.md, Cargo.toml and the `.md .toml .rs .sh .wgsl .py .txt` files under docs/, src/,
//! tests/, experiments/, assets/, scripts/ and benches/. The words this guard looks for are
//! spelt in pieces below, so that its own file passes too.

use std::path::{Path, PathBuf};

/// The extensions scanned.
const TEXT: [&str; 7] = ["md", "toml", "rs", "sh", "wgsl", "py", "txt"];

/// The folders scanned (when present) and the single files.
const FOLDERS: [&str; 8] = [
    "bindings",
    "docs",
    "src",
    "tests",
    "experiments",
    "assets",
    "scripts",
    "benches",
];
const FILES: [&str; 2] = ["README.md", "Cargo.toml"];

/// The folder beside the project that a user's clone lacks.
const SIBLING: &str = concat!("..", "/shared");

fn is_word(c: u8) -> bool {
    c.is_ascii_alphanumeric() || c == b'_'
}

/// Does `s[i..]` start a word?
fn word_start(s: &[u8], i: usize) -> bool {
    i == 0 || !is_word(s[i - 1])
}

fn digits(s: &[u8], i: usize) -> usize {
    s[i.min(s.len())..]
        .iter()
        .take_while(|c| c.is_ascii_digit())
        .count()
}

fn spaces(s: &[u8], i: usize) -> usize {
    s[i.min(s.len())..]
        .iter()
        .take_while(|c| c.is_ascii_whitespace())
        .count()
}

/// Every index where the word `w` (optionally plural) starts in `s`, with the index after it.
fn words<'a>(s: &'a [u8], w: &'a str) -> impl Iterator<Item = usize> + 'a {
    (0..s.len()).filter_map(move |i| {
        if !(s[i..].starts_with(w.as_bytes()) && word_start(s, i)) {
            return None;
        }
        let mut j = i + w.len();
        if s.get(j) == Some(&b's') {
            j += 1;
        }
        Some(j)
    })
}

/// `d+/d+` at `i`: the index after it.
fn fraction(s: &[u8], i: usize) -> Option<usize> {
    let a = digits(s, i);
    if a == 0 || s.get(i + a) != Some(&b'/') {
        return None;
    }
    let b = digits(s, i + a + 1);
    (b > 0).then_some(i + a + 1 + b)
}

/// `\bsessions?\s+\d`
fn session_number(s: &[u8]) -> bool {
    let w = concat!("sess", "ion");
    words(s, w).any(|j| {
        let n = spaces(s, j);
        n > 0 && digits(s, j + n) > 0
    })
}

/// `\bissues?\s*\[?\d+/\d+\]?`
fn issue_fraction(s: &[u8]) -> bool {
    let w = concat!("iss", "ue");
    words(s, w).any(|j| {
        let mut k = j + spaces(s, j);
        if s.get(k) == Some(&b'[') {
            k += 1;
        }
        fraction(s, k).is_some()
    })
}

/// `\[\d+/\d+\]`
fn bracket_fraction(s: &[u8]) -> bool {
    (0..s.len())
        .any(|i| s[i] == b'[' && fraction(s, i + 1).is_some_and(|j| s.get(j) == Some(&b']')))
}

/// `\bissue\s+#?\d+`
fn issue_number(s: &[u8]) -> bool {
    let w = concat!("iss", "ue");
    (0..s.len()).any(|i| {
        if !(s[i..].starts_with(w.as_bytes()) && word_start(s, i)) {
            return false;
        }
        let j = i + w.len();
        let n = spaces(s, j);
        let mut k = j + n;
        if s.get(k) == Some(&b'#') {
            k += 1;
        }
        n > 0 && digits(s, k) > 0
    })
}

fn contains(s: &[u8], needle: &str) -> bool {
    s.windows(needle.len()).any(|w| w == needle.as_bytes())
}

/// `\.\./shared`, outside the reference rollouts that tests may read beside the project
/// (and skip, saying so, where they are absent): `tests/` may name `<SIBLING>/reference`.
fn sibling_folder(s: &[u8], in_tests: bool) -> bool {
    let mut i = 0;
    while let Some(at) = s[i..]
        .windows(SIBLING.len())
        .position(|w| w == SIBLING.as_bytes())
    {
        let end = i + at + SIBLING.len();
        if !(in_tests && s[end..].starts_with(b"/reference")) {
            return true;
        }
        i = end;
    }
    false
}

/// A home folder: `/home/` and a name.
fn home_dir(s: &[u8]) -> bool {
    let w = concat!("/ho", "me/");
    (0..s.len()).any(|i| {
        s[i..].starts_with(w.as_bytes()) && s.get(i + w.len()).is_some_and(|&c| is_word(c))
    })
}

/// The patterns a line of `path` hits, by name (the line is matched lowercased). In Rust and
/// WGSL files a bracketed fraction counts only in the comment part of a line: indexing by a
/// quotient is code.
fn hits(path: &str, line: &str) -> Vec<&'static str> {
    let lower = line.to_ascii_lowercase();
    let s = lower.as_bytes();
    let code_file = path.ends_with(".rs") || path.ends_with(".wgsl");
    let comment = match (code_file, lower.find("//")) {
        (true, Some(i)) => &s[i..],
        (true, None) => &[][..],
        (false, _) => s,
    };
    let in_tests = path.starts_with("tests/");
    let mut out = Vec::new();
    let checks: [(&'static str, bool); 9] = [
        ("session-number", session_number(s)),
        ("issue-fraction", issue_fraction(s)),
        ("bracket-fraction", bracket_fraction(comment)),
        ("issue-number", issue_number(s)),
        ("sibling-folder", sibling_folder(s, in_tests)),
        ("baselines-file", contains(s, concat!("baselines", ".md"))),
        ("work-path", contains(s, concat!("/wo", "rk/"))),
        ("root-path", contains(s, concat!("/ro", "ot/"))),
        ("home-path", home_dir(s)),
    ];
    for (name, hit) in checks {
        if hit {
            out.push(name);
        }
    }
    out
}

/// Every line of `text` (the file `path`) that hits a pattern, as `path:line: pattern: text`.
fn talk(path: &str, text: &str) -> Vec<String> {
    let mut out = Vec::new();
    for (n, line) in text.lines().enumerate() {
        for p in hits(path, line) {
            let shown: String = line.trim().chars().take(120).collect();
            out.push(format!("{path}:{}: {p}: {shown}", n + 1));
        }
    }
    out
}

fn walk(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    let mut entries: Vec<_> = entries.map(|e| e.unwrap().path()).collect();
    entries.sort();
    for p in entries {
        if p.is_dir() {
            walk(&p, out);
        } else if p
            .extension()
            .and_then(|e| e.to_str())
            .is_some_and(|e| TEXT.contains(&e))
        {
            out.push(p);
        }
    }
}

#[test]
fn the_tree_speaks_of_the_software_only() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut files: Vec<PathBuf> = FILES.iter().map(|f| root.join(f)).collect();
    for d in FOLDERS {
        walk(&root.join(d), &mut files);
    }
    assert!(files.len() > 50, "only {} files found", files.len());
    let mut all = Vec::new();
    for f in &files {
        let rel = f
            .strip_prefix(root)
            .unwrap()
            .to_string_lossy()
            .replace('\\', "/");
        let text = String::from_utf8_lossy(&std::fs::read(f).unwrap()).into_owned();
        all.extend(talk(&rel, &text));
    }
    assert!(
        all.is_empty(),
        "{} lines speak of work periods, tickets or other places:\n{}",
        all.len(),
        all.join("\n")
    );
}

#[test]
fn the_matcher_flags_each_pattern_and_passes_code() {
    let (session, issue) = (concat!("Sess", "ion"), concat!("Iss", "ue"));
    let flagged = [
        (
            format!("// measured in {session} 12 on the cluster"),
            "session-number",
        ),
        (format!("({session}s 1–3)"), "session-number"),
        (
            format!("//! peak ≤ 1.2× ({issue} [{}/9])", 9),
            "issue-fraction",
        ),
        (format!("{issue}s {}/9 and 8/9", 6), "issue-fraction"),
        (format!("x // see [{}/9] item 2", 7), "bracket-fraction"),
        (
            format!("/// the learner ({issue} 11 part 1)"),
            "issue-number",
        ),
        (format!("fixes {issue} #4"), "issue-number"),
        (format!("//! read `{SIBLING}/STYLE.md`"), "sibling-folder"),
        (
            format!("(`{}`)", concat!("Baselines", ".md")),
            "baselines-file",
        ),
        (
            format!("cp x {}exp/bin", concat!("/wo", "rk/")),
            "work-path",
        ),
        (format!("# {}", concat!("/ro", "ot/.cargo")), "root-path"),
        (format!("{}ana/x", concat!("/ho", "me/")), "home-path"),
    ];
    for (line, pattern) in &flagged {
        let found = hits("src/a.rs", line);
        assert!(found.contains(pattern), "{line:?}: {found:?}");
        let reported = talk("src/a.rs", &format!("fine\n{line}\n"));
        assert!(
            reported
                .iter()
                .any(|r| r.starts_with(&format!("src/a.rs:2: {pattern}: "))),
            "{reported:?}"
        );
    }
    // code and plain prose pass: indexing by a quotient, issues without numbers, sessions of
    // a server, the reference rollouts beside the project in tests, a bare /home
    let clean = [
        format!("let half = v[{}/2]; let q = m[n/2];", 1),
        format!("// an {issue} with the GPU adapter; {issue}s are reported"),
        format!("a {session} key; {session}-less"),
        format!("the ratio {}/9 of the seeds", 6),
        "see /home or the working tree".to_string(),
    ];
    for line in &clean {
        assert_eq!(hits("src/a.rs", line), Vec::<&str>::new(), "{line:?}");
    }
    let reference = format!("join(\"{SIBLING}/reference/gymnasium-v5\")");
    assert!(hits("tests/suite/envs.rs", &reference).is_empty());
    assert_eq!(hits("src/envs.rs", &reference), ["sibling-folder"]);
    // `[n/m]` in markdown counts anywhere on the line, in Rust only in a comment
    let bracket = format!("| [{}/9] |", 7);
    assert_eq!(hits("README.md", &bracket), ["bracket-fraction"]);
    assert!(hits("src/a.rs", &format!("let x = v[{}/9];", 7)).is_empty());
}
