//! Every relative link of README.md and docs/**/*.md resolves: the file it names exists
//! (relative to the markdown file) and its `#anchor` is a heading of the target (or of the
//! file itself for a bare `#anchor`), under GitHub's heading ids. Links to `http(s)://`,
//! `mailto:` and the like are not followed; code blocks and inline code hold no links.

use std::collections::HashSet;
use std::path::{Path, PathBuf};

/// GitHub's id of a heading whose text (markdown removed) is `text`: lowercase, every
/// character but letters, digits, `-`, `_` and spaces dropped, spaces turned into `-`. The
/// `n`-th repeat of an id gets `-n` appended ([`anchors`]).
fn slug(text: &str) -> String {
    text.trim()
        .to_lowercase()
        .chars()
        .filter(|c| c.is_alphanumeric() || matches!(c, '-' | '_' | ' '))
        .map(|c| if c == ' ' { '-' } else { c })
        .collect()
}

/// The text a heading shows: links and images reduced to their text, inline code to its
/// contents, emphasis markers and HTML tags dropped.
fn heading_text(md: &str) -> String {
    let chars: Vec<char> = md.chars().collect();
    let mut out = String::new();
    let mut i = 0;
    while i < chars.len() {
        match chars[i] {
            '`' => {
                // inline code: its contents as they are
                let close = (i + 1..chars.len()).find(|&j| chars[j] == '`');
                match close {
                    Some(j) => {
                        out.extend(&chars[i + 1..j]);
                        i = j + 1;
                    }
                    None => i += 1,
                }
            }
            '!' if chars.get(i + 1) == Some(&'[') => i += 1,
            '[' | ']' | '*' => i += 1,
            '(' if i > 0 && chars[i - 1] == ']' => {
                // a link's target: dropped
                let close = (i..chars.len()).find(|&j| chars[j] == ')');
                i = close.map_or(chars.len(), |j| j + 1);
            }
            '<' => {
                let close = (i..chars.len()).find(|&j| chars[j] == '>');
                match close {
                    Some(j)
                        if chars
                            .get(i + 1)
                            .is_some_and(|c| c.is_alphabetic() || *c == '/') =>
                    {
                        i = j + 1
                    }
                    _ => {
                        out.push('<');
                        i += 1;
                    }
                }
            }
            c => {
                out.push(c);
                i += 1;
            }
        }
    }
    out
}

/// Is `line` a code fence (``` or ~~~, up to three spaces in)? Its marker if so.
fn fence(line: &str) -> Option<&str> {
    let t = line.trim_start_matches(' ');
    if line.len() - t.len() > 3 {
        return None;
    }
    ["```", "~~~"].into_iter().find(|m| t.starts_with(m))
}

/// The lines of a markdown file outside its fenced code blocks, with their numbers (from 1).
fn prose(text: &str) -> Vec<(usize, &str)> {
    let mut out = Vec::new();
    let mut open: Option<&str> = None;
    for (n, line) in text.lines().enumerate() {
        match (open, fence(line)) {
            (None, Some(m)) => open = Some(m),
            (Some(o), Some(m))
                if m == o
                    && line.trim()[m.len()..]
                        .trim_matches(&['`', '~'][..])
                        .is_empty() =>
            {
                open = None
            }
            (None, None) => out.push((n + 1, line)),
            _ => {}
        }
    }
    out
}

/// The ATX heading (`#` … `######`) on `line`, its text without the markers.
fn atx(line: &str) -> Option<&str> {
    let t = line.trim_start_matches(' ');
    if line.len() - t.len() > 3 {
        return None;
    }
    let hashes = t.chars().take_while(|&c| c == '#').count();
    if !(1..=6).contains(&hashes) {
        return None;
    }
    let rest = &t[hashes..];
    if !(rest.is_empty() || rest.starts_with(' ') || rest.starts_with('\t')) {
        return None;
    }
    let rest = rest.trim();
    // a closing run of #s
    let closed = rest.trim_end_matches('#');
    Some(if closed.is_empty() || closed.ends_with(' ') {
        closed.trim_end()
    } else {
        rest
    })
}

/// The anchors of a markdown file: its headings' ids (ATX and setext, repeats numbered) and
/// the `id`/`name` of HTML anchors.
fn anchors(text: &str) -> HashSet<String> {
    let mut seen: std::collections::HashMap<String, usize> = Default::default();
    let mut out = HashSet::new();
    let mut add = |text: &str, out: &mut HashSet<String>| {
        let base = slug(&heading_text(text));
        let n = seen.entry(base.clone()).or_insert(0);
        out.insert(if *n == 0 {
            base.clone()
        } else {
            format!("{base}-{n}")
        });
        *n += 1;
    };
    let lines = prose(text);
    for (k, &(n, line)) in lines.iter().enumerate() {
        if let Some(h) = atx(line) {
            add(h, &mut out);
            continue;
        }
        // setext: a paragraph line, then a line of = or - right below it
        let under = line.trim();
        let is_underline = line.len() - line.trim_start().len() <= 3
            && !under.is_empty()
            && (under.chars().all(|c| c == '=') || under.chars().all(|c| c == '-'));
        if is_underline && k > 0 {
            let (pn, prev) = lines[k - 1];
            let p = prev.trim();
            let paragraph = pn + 1 == n
                && !p.is_empty()
                && atx(prev).is_none()
                && !p.starts_with(['|', '>', '-', '*', '+'])
                && !p.chars().next().is_some_and(|c| c.is_ascii_digit());
            if paragraph {
                add(p, &mut out);
            }
        }
        for attr in ["id=\"", "name=\""] {
            let mut rest = line;
            while let Some(at) = rest.find(attr) {
                rest = &rest[at + attr.len()..];
                if let Some(end) = rest.find('"') {
                    out.insert(rest[..end].to_string());
                }
            }
        }
    }
    out
}

/// `line` with its inline code spans blanked.
fn without_code_spans(line: &str) -> String {
    let mut out = String::with_capacity(line.len());
    let mut in_code = false;
    for c in line.chars() {
        if c == '`' {
            in_code = !in_code;
            out.push(' ');
        } else {
            out.push(if in_code { ' ' } else { c });
        }
    }
    out
}

/// The link targets on `line`: inline links and images `[text](target "title")`,
/// `[text](<target>)`, and reference definitions `[id]: target`.
fn targets(line: &str) -> Vec<String> {
    let line = without_code_spans(line);
    let mut out = Vec::new();
    let mut rest = line.as_str();
    while let Some(at) = rest.find("](") {
        rest = &rest[at + 2..];
        let t = rest.trim_start();
        let target = if let Some(inner) = t.strip_prefix('<') {
            inner.split('>').next().unwrap_or("")
        } else {
            // up to the closing parenthesis (nested pairs kept) or a title
            let mut depth = 0;
            let end = t
                .char_indices()
                .find(|&(_, c)| match c {
                    '(' => {
                        depth += 1;
                        false
                    }
                    ')' if depth == 0 => true,
                    ')' => {
                        depth -= 1;
                        false
                    }
                    c => c.is_whitespace(),
                })
                .map_or(t.len(), |(i, _)| i);
            &t[..end]
        };
        out.push(target.to_string());
    }
    let t = line.trim_start();
    if t.starts_with('[') && !t.starts_with("[^") {
        if let Some(end) = t.find("]:") {
            if let Some(target) = t[end + 2..].split_whitespace().next() {
                out.push(target.trim_matches(&['<', '>'][..]).to_string());
            }
        }
    }
    out
}

/// Does `target` leave the repository (a URL scheme such as `https:` or `mailto:`)?
fn external(target: &str) -> bool {
    match target.find(':') {
        Some(i) => {
            let scheme = &target[..i];
            !scheme.is_empty()
                && scheme
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || matches!(c, '+' | '-' | '.'))
                && !target[..i].contains('/')
        }
        None => false,
    }
}

/// `%20` and the like in a link target, decoded.
fn percent_decoded(s: &str) -> String {
    let bytes = s.as_bytes();
    let mut out = Vec::with_capacity(bytes.len());
    let mut i = 0;
    while i < bytes.len() {
        if bytes[i] == b'%' {
            if let Some(b) = s
                .get(i + 1..i + 3)
                .and_then(|h| u8::from_str_radix(h, 16).ok())
            {
                out.push(b);
                i += 3;
                continue;
            }
        }
        out.push(bytes[i]);
        i += 1;
    }
    String::from_utf8_lossy(&out).into_owned()
}

/// Every broken relative link of the markdown file `file` (with the contents `text`), as
/// `file:line: what`. `read` gives another file's contents (`None` when it does not exist;
/// a directory reads as `Some("")`).
fn broken(file: &Path, text: &str, read: &dyn Fn(&Path) -> Option<String>) -> Vec<String> {
    let mut out = Vec::new();
    let own = anchors(text);
    let dir = file.parent().unwrap_or(Path::new(""));
    for (n, line) in prose(text) {
        for target in targets(line) {
            if target.is_empty() || external(&target) {
                continue;
            }
            let (path, anchor) = match target.split_once('#') {
                Some((p, a)) => (p, Some(a)),
                None => (target.as_str(), None),
            };
            let at = format!("{}:{n}", file.display());
            let theirs = if path.is_empty() {
                None
            } else {
                let p = dir.join(percent_decoded(path));
                match read(&p) {
                    Some(t) => Some(t),
                    None => {
                        out.push(format!("{at}: `{target}`: {} does not exist", p.display()));
                        continue;
                    }
                }
            };
            if let Some(a) = anchor {
                let markdown = path.is_empty() || path.ends_with(".md");
                let ids = theirs.as_deref().map(anchors);
                let found = ids.as_ref().unwrap_or(&own).contains(&percent_decoded(a));
                if markdown && !found {
                    out.push(format!("{at}: `{target}`: no heading with the id `{a}`"));
                }
            }
        }
    }
    out
}

/// README.md and every `.md` under docs/ (when it exists), sorted.
fn markdown_files(root: &Path) -> Vec<PathBuf> {
    fn walk(dir: &Path, out: &mut Vec<PathBuf>) {
        let Ok(entries) = std::fs::read_dir(dir) else {
            return;
        };
        let mut entries: Vec<_> = entries.map(|e| e.unwrap().path()).collect();
        entries.sort();
        for p in entries {
            if p.is_dir() {
                walk(&p, out);
            } else if p.extension().is_some_and(|e| e == "md") {
                out.push(p);
            }
        }
    }
    let mut out = vec![root.join("README.md")];
    walk(&root.join("docs"), &mut out);
    out
}

fn read_on_disk(p: &Path) -> Option<String> {
    if p.is_dir() {
        return Some(String::new());
    }
    std::fs::read(p)
        .ok()
        .map(|b| String::from_utf8_lossy(&b).into_owned())
}

#[test]
fn readme_and_docs_links_resolve() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let files = markdown_files(root);
    let mut all = Vec::new();
    let mut links = 0;
    for f in &files {
        let text = std::fs::read_to_string(f).unwrap();
        links += prose(&text)
            .iter()
            .map(|(_, l)| targets(l).len())
            .sum::<usize>();
        let rel = f.strip_prefix(root).unwrap();
        let resolve = |p: &Path| read_on_disk(&root.join(p));
        all.extend(broken(rel, &text, &resolve));
    }
    eprintln!("{} markdown files, {links} links", files.len());
    assert!(links > 0, "no links found: the parser is broken");
    assert!(
        all.is_empty(),
        "{} broken links:\n{}",
        all.len(),
        all.join("\n")
    );
}

#[test]
fn slugs_follow_github() {
    assert_eq!(slug("Quick start"), "quick-start");
    assert_eq!(
        slug(&heading_text("Training (`contrairl-gpu train`)")),
        "training-contrairl-gpu-train"
    );
    assert_eq!(
        slug(&heading_text("Methods: C-AIRL and SFM (`train --method`)")),
        "methods-c-airl-and-sfm-train---method"
    );
    assert_eq!(
        slug("The expert–learner margin (1–3)"),
        "the-expertlearner-margin-13"
    );
    assert_eq!(
        slug("Where a quick epoch's time goes"),
        "where-a-quick-epochs-time-goes"
    );
    assert_eq!(slug("run_lock & `x.rs`"), "run_lock--xrs");
    assert_eq!(slug("Über ≤ 1.2×"), "über--12");
    assert_eq!(
        slug(&heading_text("See [the engine](docs/engine.md) **now**")),
        "see-the-engine-now"
    );
    let text = "# Setup\n## Environments\ntext\n```sh\n# not a heading\n```\n### Environments\n\
                ## Environments\nSetext one\n==========\n<a id=\"custom\"></a>\n";
    let ids = anchors(text);
    for id in [
        "setup",
        "environments",
        "environments-1",
        "environments-2",
        "setext-one",
        "custom",
    ] {
        assert!(ids.contains(id), "{id} not in {ids:?}");
    }
    assert!(!ids.contains("not-a-heading"), "{ids:?}");
}

#[test]
fn a_broken_link_is_named_with_its_line() {
    let docs = "# Engine\n## CPU backend\n";
    let read = |p: &Path| -> Option<String> {
        match p.to_str().unwrap() {
            "docs/engine.md" => Some(docs.to_string()),
            "docs" | "assets" => Some(String::new()),
            _ => None,
        }
    };
    let readme = "\
# Title
## Usage
[ok](#usage), [ok](docs/engine.md#cpu-backend), [ok](docs/engine.md) ![ok](assets)
[web](https://example.com/#nowhere) [mail](mailto:a@b.c) `[code](#nowhere)`
```md
[in a code block](#nowhere)
```
[missing anchor](#usag) and [missing file](docs/gone.md)
[wrong anchor elsewhere](docs/engine.md#gpu-backend \"title\")
[ref]: docs/also-gone.md
";
    let found = broken(Path::new("README.md"), readme, &read);
    assert_eq!(found.len(), 4, "{found:#?}");
    assert!(found[0].starts_with("README.md:8: `#usag`"), "{found:#?}");
    assert!(
        found[1].starts_with("README.md:8: `docs/gone.md`"),
        "{found:#?}"
    );
    assert!(
        found[2].starts_with("README.md:9: `docs/engine.md#gpu-backend`"),
        "{found:#?}"
    );
    assert!(
        found[3].starts_with("README.md:10: `docs/also-gone.md`"),
        "{found:#?}"
    );
    // relative to the linking file: docs/a.md's `engine.md` is docs/engine.md
    assert!(broken(Path::new("docs/a.md"), "[e](engine.md#engine)", &read).is_empty());
    assert_eq!(
        broken(Path::new("docs/a.md"), "[e](../engine.md)", &read).len(),
        1
    );
}
