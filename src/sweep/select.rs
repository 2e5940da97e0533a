//! `sweep --only`: the grid points one command acts on, chosen by run-name patterns in
//! which `*` stands for any run of characters (`sfm_*`, `*_seed-0`, `contrairl_seed-*`).

/// Whether `name` matches `pattern`: `*` matches any run of characters (the empty one
/// included), every other character only itself.
pub fn glob_match(pattern: &str, name: &str) -> bool {
    let (p, n): (Vec<char>, Vec<char>) = (pattern.chars().collect(), name.chars().collect());
    let (mut i, mut j) = (0, 0);
    // the last `*` seen and the name position it was tried at, to backtrack to
    let mut star: Option<(usize, usize)> = None;
    while j < n.len() {
        if i < p.len() && p[i] == '*' {
            star = Some((i, j));
            i += 1;
        } else if i < p.len() && p[i] == n[j] {
            i += 1;
            j += 1;
        } else if let Some((si, sj)) = star {
            // let that `*` swallow one more character
            i = si + 1;
            j = sj + 1;
            star = Some((si, sj + 1));
        } else {
            return false;
        }
    }
    p[i..].iter().all(|&c| c == '*')
}

/// For each of `names` (a grid's run names, in its order), whether it matches one of the
/// comma-separated `patterns` (every name when there are none: no `--only`). A pattern that
/// matches no run is an error that lists the grid's names: a typo must not quietly select
/// nothing.
pub fn select(patterns: Option<&str>, names: &[&str]) -> anyhow::Result<Vec<bool>> {
    let Some(patterns) = patterns else {
        return Ok(vec![true; names.len()]);
    };
    let patterns: Vec<&str> = patterns
        .split(',')
        .map(str::trim)
        .filter(|p| !p.is_empty())
        .collect();
    anyhow::ensure!(
        !patterns.is_empty(),
        "--only needs at least one run-name pattern, e.g. --only 'sfm_*' or --only 'contrairl_seed-*,c-airl_*'"
    );
    for p in &patterns {
        anyhow::ensure!(
            names.iter().any(|n| glob_match(p, n)),
            "--only `{p}` matches none of the grid's {} runs ({}); `*` stands for any characters",
            names.len(),
            names.join(", ")
        );
    }
    Ok(names
        .iter()
        .map(|n| patterns.iter().any(|p| glob_match(p, n)))
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_star_matches_any_run_of_characters_and_nothing_else_is_a_wildcard() {
        assert!(glob_match("sfm_*", "sfm_seed-0"));
        assert!(glob_match("*_seed-0", "c-airl_seed-0"));
        assert!(glob_match("*", ""));
        assert!(glob_match("c*l_seed-*", "contrairl_seed-2"));
        assert!(glob_match("a*b*c", "abbbc"));
        assert!(glob_match("a*b*c", "axbyc"));
        assert!(glob_match("contrairl_seed-0", "contrairl_seed-0"));
        assert!(!glob_match("contrairl_seed-0", "contrairl_seed-01"));
        assert!(!glob_match("contrairl_*", "contrairl-eq3_seed-0"));
        assert!(!glob_match("a*b*c", "axbyd"));
        assert!(!glob_match("sfm_?", "sfm_1"));
        assert!(!glob_match("", "x"));
    }

    #[test]
    fn select_keeps_the_grid_order_and_refuses_a_pattern_that_matches_nothing() {
        let names = [
            "sfm_seed-0",
            "contrairl_seed-0",
            "sfm_seed-1",
            "c-airl_seed-0",
        ];
        assert_eq!(
            select(Some("c-airl_*, sfm_*"), &names).unwrap(),
            [true, false, true, true]
        );
        let e = select(Some("sfm_*,trairl_*"), &names)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("`trairl_*` matches none of the grid's 4 runs"),
            "{e}"
        );
        assert!(e.contains("contrairl_seed-0"), "{e}");
        assert!(select(Some(" , "), &names).is_err());
        assert_eq!(select(None, &names).unwrap(), [true; 4]);
    }
}
