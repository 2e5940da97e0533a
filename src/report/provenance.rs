//! The one provenance line under a table: the builds (commit and profile), devices, threads
//! and CPUs that made its runs, read from each run's `provenance.jsonl`, and how many runs
//! predate that record.

use std::collections::BTreeMap;

use super::runs::RunRecord;

/// `Provenance: commit 0123456789 (release build), cpu (1 thread, faer GEMM), AMD EPYC — 6
/// runs; …`: one entry per distinct (commit, profile, device, CPU), with the runs that have a
/// segment of it (a run resumed by another build counts under both), in the order first met.
pub fn line<'a>(runs: impl IntoIterator<Item = &'a RunRecord>) -> String {
    let mut order: Vec<String> = Vec::new();
    let mut count: BTreeMap<String, usize> = BTreeMap::new();
    let mut unrecorded = 0;
    let mut total = 0;
    for r in runs {
        total += 1;
        if r.provenance.is_empty() {
            unrecorded += 1;
            continue;
        }
        let mut seen: Vec<String> = Vec::new();
        for s in &r.provenance {
            let key = format!(
                "commit {} ({} build), {}, {}",
                s.commit, s.profile, s.device, s.cpu
            );
            if seen.contains(&key) {
                continue;
            }
            seen.push(key.clone());
            if !count.contains_key(&key) {
                order.push(key.clone());
            }
            *count.entry(key).or_default() += 1;
        }
    }
    let runs_word = |n: usize| {
        if n == 1 {
            "1 run".to_string()
        } else {
            format!("{n} runs")
        }
    };
    let mut parts: Vec<String> = order
        .iter()
        .map(|k| format!("{k} — {}", runs_word(count[k])))
        .collect();
    if unrecorded > 0 {
        let which = if unrecorded == total {
            format!(
                "not recorded ({} made before run directories recorded their build)",
                runs_word(unrecorded)
            )
        } else {
            format!(
                "not recorded for {} (made before run directories recorded their build)",
                runs_word(unrecorded)
            )
        };
        parts.push(which);
    }
    format!("Provenance: {}.", parts.join("; "))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::irl::run::provenance::Segment;

    fn run(segments: Vec<Segment>) -> RunRecord {
        let mut config = crate::irl::config::TrainConfig::preset("quick").unwrap();
        config.run.seed = 0;
        RunRecord {
            dir: "runs/x".into(),
            name: "x".into(),
            spec: Default::default(),
            config,
            rows: vec![],
            oracle: None,
            scores: vec![],
            provenance: segments,
        }
    }

    fn seg(commit: &str, first: usize) -> Segment {
        Segment {
            first_epoch: first,
            commit: commit.into(),
            profile: "release".into(),
            device: "cpu (1 thread, faer GEMM)".into(),
            threads: 1,
            cpu: "AMD EPYC".into(),
        }
    }

    #[test]
    fn one_entry_per_build_counting_runs_not_segments_and_the_unrecorded_said() {
        let runs = [
            run(vec![seg("aaaaaaaaaa", 1), seg("aaaaaaaaaa", 5)]),
            run(vec![seg("aaaaaaaaaa", 1), seg("bbbbbbbbbb", 9)]),
            run(vec![]),
        ];
        assert_eq!(
            line(&runs),
            "Provenance: commit aaaaaaaaaa (release build), cpu (1 thread, faer GEMM), AMD EPYC — 2 runs; \
             commit bbbbbbbbbb (release build), cpu (1 thread, faer GEMM), AMD EPYC — 1 run; \
             not recorded for 1 run (made before run directories recorded their build)."
        );
        assert_eq!(
            line(&runs[2..]),
            "Provenance: not recorded (1 run made before run directories recorded their build)."
        );
    }
}
