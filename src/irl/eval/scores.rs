//! A fair, stable score for a run: per context, the learner's ground-truth return averaged
//! over the last `k` epochs, placed between a uniform-random policy (0) and the **oracle** —
//! SAC on the ground-truth reward under the same protocol, preset, budget and seed (1):
//!
//! ```text
//! oracle-normalised = (R − R_random) / (R_oracle − R_random)
//! expert-normalised = R / R_expert                 (the paper's reading, beside it)
//! ```
//!
//! plus Pearson r of learned vs ground-truth return across the run's epochs, per context (the
//! paper's learning-curve reading; contexts of different scales are never pooled).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use serde::{Deserialize, Serialize};

use crate::algo::episodes::record_uniform;
use crate::envs::{ContextTable, Env};
use crate::stats::mean_std;

use crate::irl::config::TrainConfig;
use crate::irl::eval::metrics::MetricsRow;
use crate::stats::pearson;

/// Episodes of the uniform-random policy per context.
pub const RANDOM_EPISODES: usize = 10;

/// Mean ground-truth return of a uniform-random policy (actions ~ U[−1, 1]) per context, in
/// table order, over [`RANDOM_EPISODES`] episodes from fixed seeds (the same for every run).
/// They depend on the table alone, so a process computes them once per table (every run
/// of a test binary or of one process shares them).
pub fn random_returns(table: &ContextTable) -> anyhow::Result<Vec<f64>> {
    static KNOWN: Mutex<BTreeMap<String, Vec<f64>>> = Mutex::new(BTreeMap::new());
    let key = format!("{table:?}");
    if let Some(r) = KNOWN.lock().expect("not poisoned").get(&key) {
        return Ok(r.clone());
    }
    let env_model = Env::load_model(table.env)?;
    let returns = table
        .contexts
        .iter()
        .map(|c| {
            let make_env = |s: u64| Env::for_context(table, c, env_model.clone(), s);
            let episodes = record_uniform(
                &make_env,
                RANDOM_EPISODES,
                0xDA7A_0000 ^ ((c.id as u64) << 32),
            )?;
            let returns: Vec<f64> = episodes.iter().map(|t| t.ret()).collect();
            Ok(mean_std(&returns).0)
        })
        .collect::<anyhow::Result<Vec<f64>>>()?;
    KNOWN
        .lock()
        .expect("not poisoned")
        .insert(key, returns.clone());
    Ok(returns)
}

/// The oracle of a protocol: per context, the mean ground-truth return of its last
/// `score_epochs` epochs, from a `ground-truth` run (`contrairl-gpu train --oracle`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Oracle {
    /// [`oracle_key`] of the protocol it was made with.
    pub key: String,
    pub env: String,
    pub epochs: usize,
    pub score_epochs: usize,
    /// Context name → last-epochs mean ground-truth return.
    pub returns: BTreeMap<String, f64>,
}

/// What the oracle depends on — env, context table, epochs, seed, evaluation, SAC — as a
/// short hash (CRC-32 of its TOML), so every method and ablation with the same protocol
/// shares one oracle run. The encoder settings do not enter: SAC on the ground truth does
/// not see them.
pub fn oracle_key(env: &str, contexts: Option<&Path>, config: &TrainConfig) -> String {
    #[derive(Serialize)]
    struct Key<'a> {
        env: &'a str,
        contexts: Option<String>,
        epochs: usize,
        seed: u64,
        eval_episodes: usize,
        score_epochs: usize,
        policy: &'a crate::irl::config::PolicyConfig,
    }
    let key = Key {
        env,
        contexts: contexts.map(|p| p.display().to_string()),
        epochs: config.run.epochs,
        seed: config.run.seed,
        eval_episodes: config.run.eval_episodes,
        score_epochs: config.run.score_epochs,
        policy: &config.policy,
    };
    let text = toml::to_string(&key).expect("the oracle key serialises");
    format!("{env}-{:08x}", crc32fast::hash(text.as_bytes()))
}

/// `<cache>/<key>/`: the oracle run's directory; its `oracle.json` holds the [`Oracle`].
pub fn oracle_dir(cache: &Path, key: &str) -> PathBuf {
    cache.join(key)
}

/// The cached oracle of `key`, if it was made.
pub fn load_oracle(cache: &Path, key: &str) -> anyhow::Result<Option<Oracle>> {
    let path = oracle_dir(cache, key).join("oracle.json");
    if !path.exists() {
        return Ok(None);
    }
    let text = std::fs::read_to_string(&path)?;
    let o: Oracle = serde_json::from_str(&text)
        .map_err(|e| anyhow::anyhow!("{}: not an oracle file: {e}", path.display()))?;
    anyhow::ensure!(
        o.key == key,
        "{}: made for protocol {}, not {key}",
        path.display(),
        o.key
    );
    Ok(Some(o))
}

/// The shipped oracles (made on this project's machine for the quick preset; `assets/oracle/`
/// of the clone, relative to the working directory like the default demo directory).
pub const SHIPPED_ORACLES: &str = "assets/oracle";

/// The oracle of `key`: from `cache` if made there, else from [`SHIPPED_ORACLES`]; with the
/// file it came from.
pub fn find_oracle(cache: &Path, key: &str) -> anyhow::Result<Option<(Oracle, PathBuf)>> {
    for dir in [cache, Path::new(SHIPPED_ORACLES)] {
        if let Some(o) = load_oracle(dir, key)? {
            return Ok(Some((o, oracle_dir(dir, key).join("oracle.json"))));
        }
    }
    Ok(None)
}

/// Per-context last-`k`-epochs mean ground-truth return of `rows`.
pub fn last_epochs_mean(rows: &[MetricsRow], k: usize) -> BTreeMap<String, f64> {
    let mut out = BTreeMap::new();
    for (context, v) in last_epochs(rows, k) {
        out.insert(context, mean_std(&v).0);
    }
    out
}

/// The first of the last `k` epochs of `rows`: the scores average epochs from here on.
fn first_scored_epoch(rows: &[MetricsRow], k: usize) -> usize {
    let last = rows.iter().map(|r| r.epoch).max().unwrap_or(0);
    last.saturating_sub(k.max(1)) + 1
}

/// Ground-truth returns (epoch means) of the last `k` epochs, per context.
fn last_epochs(rows: &[MetricsRow], k: usize) -> BTreeMap<String, Vec<f64>> {
    let first = first_scored_epoch(rows, k);
    let mut out: BTreeMap<String, Vec<f64>> = BTreeMap::new();
    for r in rows.iter().filter(|r| r.epoch >= first) {
        out.entry(r.context.clone())
            .or_default()
            .push(r.ground_truth_return);
    }
    out
}

/// Mean evaluation episode length of `context` over the last `k` epochs (`None` if a row
/// of those lacks it).
fn last_episode_length(rows: &[MetricsRow], k: usize, context: &str) -> Option<f64> {
    let first = first_scored_epoch(rows, k);
    let v: Option<Vec<f64>> = rows
        .iter()
        .filter(|r| r.epoch >= first && r.context == context)
        .map(|r| r.episode_length)
        .collect();
    v.filter(|v| !v.is_empty()).map(|v| mean_std(&v).0)
}

/// One context's scores over the last epochs of a run.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ContextScore {
    pub context: String,
    pub split: String,
    /// Mean ground-truth return over the last `epochs` epochs (each an evaluation mean).
    pub learner: f64,
    /// Std of those epoch means (how much the score swings).
    pub learner_std: f64,
    /// Epochs averaged and evaluation episodes behind them.
    pub epochs: usize,
    pub episodes: usize,
    pub random: f64,
    pub oracle: Option<f64>,
    pub expert: f64,
    /// (R − R_random) / (R_oracle − R_random); `None` without an oracle or when the oracle
    /// is not above random.
    pub oracle_normalized: Option<f64>,
    /// R / R_expert (the paper's score); `None` when the expert return is not positive.
    pub expert_normalized: Option<f64>,
    /// The expert's own oracle-normalised score, (R_expert − R_random) / (R_oracle −
    /// R_random): what a learner that imitates the demos exactly scores. Below 1 where the
    /// oracle outruns the expert, so it bounds what a reward learned from those demos can reach.
    pub expert_level: Option<f64>,
    /// Pearson r of learned vs ground-truth return across all epochs of this context.
    pub pearson_r: Option<f64>,
    /// Mean evaluation episode length over the last `epochs` epochs, in env steps (`None`
    /// where a row predates the column).
    pub episode_length: Option<f64>,
}

/// (R − lo) / (hi − lo) when hi is above lo.
pub fn normalize(r: f64, lo: f64, hi: f64) -> Option<f64> {
    (hi - lo > 1e-9).then(|| (r - lo) / (hi - lo))
}

/// Scores of every context in `rows` (table order of the first epoch's rows).
pub fn context_scores(
    rows: &[MetricsRow],
    k: usize,
    eval_episodes: usize,
    oracle: Option<&Oracle>,
) -> Vec<ContextScore> {
    let last = last_epochs(rows, k);
    let first_epoch = rows.iter().map(|r| r.epoch).min().unwrap_or(0);
    rows.iter()
        .filter(|r| r.epoch == first_epoch)
        .map(|r0| {
            let v = &last[&r0.context];
            let (learner, learner_std) = mean_std(v);
            let curve: Vec<&MetricsRow> = rows.iter().filter(|r| r.context == r0.context).collect();
            let (x, y): (Vec<f64>, Vec<f64>) = curve
                .iter()
                .map(|r| (r.learned_return, r.ground_truth_return))
                .unzip();
            let oracle_r = oracle.and_then(|o| o.returns.get(&r0.context).copied());
            ContextScore {
                context: r0.context.clone(),
                split: r0.split.clone(),
                learner,
                learner_std,
                epochs: v.len(),
                episodes: v.len() * eval_episodes,
                random: r0.random_return,
                oracle: oracle_r,
                expert: r0.expert_return,
                oracle_normalized: oracle_r.and_then(|o| normalize(learner, r0.random_return, o)),
                expert_normalized: (r0.expert_return > 0.0).then(|| learner / r0.expert_return),
                expert_level: oracle_r
                    .and_then(|o| normalize(r0.expert_return, r0.random_return, o)),
                pearson_r: pearson(&x, &y),
                episode_length: last_episode_length(rows, k, &r0.context),
            }
        })
        .collect()
}

/// Mean ± std of `f` over the scores of one split that have it.
pub fn split_mean(
    scores: &[ContextScore],
    split: &str,
    f: impl Fn(&ContextScore) -> Option<f64>,
) -> Option<(f64, f64, usize)> {
    let v: Vec<f64> = scores
        .iter()
        .filter(|s| s.split == split)
        .filter_map(f)
        .collect();
    (!v.is_empty()).then(|| {
        let (m, s) = mean_std(&v);
        (m, s, v.len())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every shipped oracle is the oracle of the quick preset's protocol for its env, its
    /// epochs and one of the seeds 0–2: a change of the SAC settings or of the key would
    /// otherwise orphan them silently (every run would print "no oracle").
    #[test]
    fn shipped_oracles_match_the_quick_protocol() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join(SHIPPED_ORACLES);
        let mut n = 0;
        for entry in std::fs::read_dir(&root).unwrap() {
            let dir = entry.unwrap().path();
            let text = std::fs::read_to_string(dir.join("oracle.json")).unwrap();
            let o: Oracle = serde_json::from_str(&text).unwrap();
            assert_eq!(dir.file_name().unwrap().to_str(), Some(o.key.as_str()));
            let mut config = crate::irl::config::TrainConfig::preset("quick").unwrap();
            config.run.epochs = o.epochs;
            let keys: Vec<String> = (0..3)
                .map(|seed| {
                    config.run.seed = seed;
                    oracle_key(&o.env, None, &config)
                })
                .collect();
            assert!(
                keys.contains(&o.key),
                "{}: key {} is none of the quick protocol's for seeds 0-2: {keys:?}",
                dir.display(),
                o.key
            );
            n += 1;
        }
        assert!(n >= 7, "{n} shipped oracles");
    }

    fn row(epoch: usize, context: &str, gt: f64, learned: f64) -> MetricsRow {
        MetricsRow {
            epoch,
            context: context.into(),
            split: "target".into(),
            ground_truth_return: gt,
            learned_return: learned,
            expert_return: 100.0,
            random_return: -10.0,
            ..MetricsRow::default()
        }
    }

    #[test]
    fn scores_average_the_last_epochs_and_normalise_between_random_and_oracle() {
        let mut rows = Vec::new();
        for e in 1..=6 {
            rows.push(row(e, "a", 10.0 * e as f64, e as f64));
            rows.push(row(e, "b", 5.0, -(e as f64)));
        }
        let oracle = Oracle {
            key: "k".into(),
            env: "swimmer".into(),
            epochs: 6,
            score_epochs: 3,
            returns: [("a".to_string(), 90.0), ("b".to_string(), -10.0)].into(),
        };
        let s = context_scores(&rows, 3, 2, Some(&oracle));
        assert_eq!(s.len(), 2);
        // a: epochs 4, 5, 6 → 50; (50 + 10) / (90 + 10) = 0.6
        assert_eq!((s[0].learner, s[0].epochs, s[0].episodes), (50.0, 3, 6));
        assert!((s[0].oracle_normalized.unwrap() - 0.6).abs() < 1e-12);
        assert!((s[0].expert_normalized.unwrap() - 0.5).abs() < 1e-12);
        assert!((s[0].pearson_r.unwrap() - 1.0).abs() < 1e-12);
        // the expert (100) against the oracle (90): (100 + 10) / (90 + 10) = 1.1
        assert!((s[0].expert_level.unwrap() - 1.1).abs() < 1e-12);
        // b: an oracle no better than random gives no oracle score; a flat curve no r
        assert_eq!(s[1].oracle_normalized, None);
        assert_eq!(s[1].expert_level, None);
        assert_eq!(s[1].pearson_r, None);
        let (m, _, n) = split_mean(&s, "target", |c| c.expert_normalized).unwrap();
        assert_eq!(n, 2);
        assert!((m - 0.275).abs() < 1e-12);
    }

    /// Every method and ablation of one protocol shares the oracle; the protocol's SAC, seed
    /// and budget select another.
    #[test]
    fn the_oracle_key_covers_what_sac_on_the_ground_truth_sees_and_nothing_else() {
        let base = TrainConfig::preset("quick").unwrap();
        let key = |c: &TrainConfig| oracle_key("halfcheetah", None, c);
        let mut other_method = base.clone();
        other_method.encoder.sampling = crate::irl::config::Sampling::Balanced;
        other_method.encoder.factorized = false;
        other_method.run.target_fraction = 0.05;
        assert_eq!(key(&base), key(&other_method));
        for change in [
            |c: &mut TrainConfig| c.run.seed = 1,
            |c: &mut TrainConfig| c.run.epochs = 3,
            |c: &mut TrainConfig| c.policy.batch_size = 64,
            |c: &mut TrainConfig| c.run.score_epochs = 2,
        ] {
            let mut c = base.clone();
            change(&mut c);
            assert_ne!(key(&base), key(&c));
        }
        assert_ne!(key(&base), oracle_key("swimmer", None, &base));
    }
}
