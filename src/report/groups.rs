//! Runs that differ only in their seed form one group (a row of the report); any other
//! config value that differs makes another group, labelled by the keys in which it differs
//! from its preset among those that vary between the env's groups (e.g.
//! `encoder.dynamics.bandwidth=1`), so ablations, target fractions and label noise come out
//! as rows of the same table. Seeds are summarised as mean ± std over the runs' split means.

use std::collections::BTreeMap;

use crate::irl::config::{CAirlConfig, SfmConfig, TrainConfig, TrairlConfig};
use crate::irl::eval::scores::{split_mean, ContextScore};
use crate::irl::method::Method;
use crate::stats::mean_std;

use super::runs::RunRecord;

/// Config keys that do not change a run's results or that are what a group spans.
const NOT_GROUPED: [&str; 2] = ["run.seed", "run.threads"];
/// Keys shown in their own column rather than the variant label.
const NOT_LABELLED: [&str; 3] = ["method", "env", "run.reward"];

/// `key=value` of every leaf of `config` (dotted TOML paths), arrays as their TOML text.
pub fn flatten(config: &TrainConfig) -> BTreeMap<String, String> {
    fn walk(prefix: &str, v: &toml::Value, out: &mut BTreeMap<String, String>) {
        match v {
            toml::Value::Table(t) => {
                for (k, v) in t {
                    let key = if prefix.is_empty() {
                        k.clone()
                    } else {
                        format!("{prefix}.{k}")
                    };
                    walk(&key, v, out);
                }
            }
            toml::Value::String(s) => {
                out.insert(prefix.to_string(), s.clone());
            }
            other => {
                out.insert(prefix.to_string(), other.to_string());
            }
        }
    }
    let mut out = BTreeMap::new();
    let v = toml::Value::try_from(config).expect("a TrainConfig always serialises");
    walk("", &v, &mut out);
    out
}

/// A value as a label shows it: an `f32` key widened to `f64` by TOML (`0.20000000298023224`)
/// back to its short form (`0.2`); everything else as it is.
pub fn pretty(v: &str) -> String {
    match v.parse::<f64>() {
        Ok(x) if v.contains(['.', 'e']) && (x as f32) as f64 == x => format!("{:?}", x as f32),
        _ => v.to_string(),
    }
}

/// What identifies a group: the run's spec and config without the seed, and without the
/// `[encoder]` section for the methods that do not read it (the baselines have their own
/// sections; a C-AIRL run made before the ConTraIRL defaults changed is the same C-AIRL).
fn identity(r: &RunRecord) -> BTreeMap<String, String> {
    let mut id = flatten(&r.config);
    for k in NOT_GROUPED {
        id.remove(k);
    }
    if r.spec.method != Method::Contrairl || r.is_oracle() {
        id.retain(|k, _| !k.starts_with("encoder."));
    }
    id.insert("method".into(), r.spec.method.key().into());
    id.insert("env".into(), r.spec.env.clone());
    id.insert("demos".into(), r.spec.demos.display().to_string());
    if let Some(h) = &r.spec.demos_sha256 {
        // runs on different demo files in the same directory are different groups
        id.insert("demos_sha256".into(), h[..h.len().min(12)].to_string());
    }
    if let Some(c) = &r.spec.contexts {
        id.insert("contexts".into(), c.display().to_string());
    }
    id
}

/// The preset a run was built from, flattened (with C-AIRL's / TraIRL's / SFM's defaults when
/// the run has a `[c_airl]` / `[trairl]` / `[sfm]` section); empty for an unknown preset name.
fn preset_of(r: &RunRecord) -> BTreeMap<String, String> {
    let Ok(mut p) = TrainConfig::preset(&r.config.run.preset) else {
        return BTreeMap::new();
    };
    if r.config.c_airl.is_some() {
        p.c_airl = Some(CAirlConfig::default());
    }
    if r.config.trairl.is_some() {
        p.trairl = Some(TrairlConfig::default());
    }
    if r.config.sfm.is_some() {
        p.sfm = Some(SfmConfig::default());
    }
    flatten(&p)
}

/// Runs of one method, env and config, any seeds.
#[derive(Clone, Debug)]
pub struct Group {
    /// `G1`, `G2`, … in report order (the key between tables, figures and CSVs).
    pub id: String,
    pub env: String,
    /// `ConTraIRL`, `C-AIRL`, or `oracle` (SAC on the ground-truth reward).
    pub method: String,
    /// `key=value, …` where the group differs from its preset among the keys that vary
    /// between the env's groups; `preset` when it differs in none.
    pub label: String,
    /// Indices of its runs, by seed.
    pub runs: Vec<usize>,
    /// What makes it a group: `key → value` of its runs' spec and config, seed aside.
    pub identity: BTreeMap<String, String>,
}

impl Group {
    /// `method` plus the label unless it is the preset.
    pub fn title(&self) -> String {
        if self.label == "preset" {
            self.method.clone()
        } else {
            format!("{} {}", self.method, self.label)
        }
    }
}

fn method_title(r: &RunRecord) -> String {
    if r.is_oracle() {
        "oracle".into()
    } else {
        r.spec.method.title().into()
    }
}

fn method_rank(r: &RunRecord) -> usize {
    match (r.is_oracle(), r.spec.method) {
        (true, _) => 9,
        (false, Method::Contrairl) => 0,
        (false, Method::CAirl) => 1,
        (false, Method::Trairl) => 2,
        (false, Method::Sfm) => 3,
    }
}

/// Groups `runs`; also returns, per env, the keys common to all its groups that differ
/// from the preset (`key=value`, the settings every row shares).
pub fn group(runs: &[RunRecord]) -> (Vec<Group>, BTreeMap<String, Vec<String>>) {
    let mut by_id: Vec<(BTreeMap<String, String>, Vec<usize>)> = Vec::new();
    for (i, r) in runs.iter().enumerate() {
        let id = identity(r);
        match by_id.iter_mut().find(|(k, _)| *k == id) {
            Some((_, v)) => v.push(i),
            None => by_id.push((id, vec![i])),
        }
    }
    let mut groups = Vec::new();
    let mut common = BTreeMap::new();
    let envs: std::collections::BTreeSet<String> =
        runs.iter().map(|r| r.spec.env.clone()).collect();
    for env in envs {
        let of_env: Vec<&(BTreeMap<String, String>, Vec<usize>)> =
            by_id.iter().filter(|(k, _)| k["env"] == env).collect();
        let keys: std::collections::BTreeSet<&String> =
            of_env.iter().flat_map(|(k, _)| k.keys()).collect();
        // among the groups that have the key: the config's keys are in every run (serde
        // defaults), the optional sections and the demo digest (older runs lack it) are not;
        // an optional key (`sfm.batch`) absent from a group that has its section is unset
        // there, which differs from a group that sets it
        let varies = |k: &str| {
            let mut present = of_env.iter().filter_map(|(id, _)| id.get(k));
            let first = present.next();
            let unset_beside = k.split_once('.').is_some_and(|(section, _)| {
                let prefix = format!("{section}.");
                of_env
                    .iter()
                    .any(|(id, _)| !id.contains_key(k) && id.keys().any(|j| j.starts_with(&prefix)))
            });
            present.any(|v| Some(v) != first) || (first.is_some() && unset_beside)
        };
        let preset0 = preset_of(&runs[of_env[0].1[0]]);
        common.insert(
            env.clone(),
            keys.iter()
                .filter(|k| !varies(k) && !NOT_LABELLED.contains(&k.as_str()))
                .filter(|k| of_env.iter().all(|(id, _)| id.contains_key(k.as_str())))
                .filter_map(|k| {
                    let v = &of_env[0].0[*k];
                    (preset0.get(*k) != Some(v) && preset0.contains_key(*k))
                        .then(|| format!("{k}={}", pretty(v)))
                })
                .collect(),
        );
        let mut rows: Vec<Group> = of_env
            .iter()
            .map(|(id, members)| {
                let r0 = &runs[members[0]];
                let preset = preset_of(r0);
                let diff: Vec<String> = id
                    .iter()
                    .filter(|(k, _)| varies(k) && !NOT_LABELLED.contains(&k.as_str()))
                    .filter(|(k, v)| preset.get(*k) != Some(*v))
                    .map(|(k, v)| format!("{k}={}", pretty(v)))
                    .collect();
                let mut members = members.clone();
                members.sort_by_key(|&i| runs[i].config.run.seed);
                Group {
                    id: String::new(),
                    env: env.clone(),
                    method: method_title(r0),
                    label: if diff.is_empty() {
                        "preset".into()
                    } else {
                        diff.join(", ")
                    },
                    runs: members,
                    identity: (*id).clone(),
                }
            })
            .collect();
        rows.sort_by(|a, b| {
            let rank = |g: &Group| method_rank(&runs[g.runs[0]]);
            (rank(a), a.label != "preset", &a.label).cmp(&(rank(b), b.label != "preset", &b.label))
        });
        groups.extend(rows);
    }
    for (i, g) in groups.iter_mut().enumerate() {
        g.id = format!("G{}", i + 1);
    }
    (groups, common)
}

/// Mean ± std over seeds of a per-run value, and how many runs had it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Stat {
    pub mean: f64,
    pub std: f64,
    pub n: usize,
}

impl Stat {
    pub fn of(values: &[f64]) -> Option<Stat> {
        (!values.is_empty()).then(|| {
            let (mean, std) = mean_std(values);
            Stat {
                mean,
                std,
                n: values.len(),
            }
        })
    }
}

/// A run's mean over one split of one score (`None` without any).
pub type Score = fn(&ContextScore) -> Option<f64>;

/// The six columns of a group row: (split, score name, score).
pub const COLUMNS: [(&str, &str, Score); 6] = [
    ("target", "oracle", |c| c.oracle_normalized),
    ("target", "expert", |c| c.expert_normalized),
    ("source", "oracle", |c| c.oracle_normalized),
    ("source", "expert", |c| c.expert_normalized),
    ("target", "r", |c| c.pearson_r),
    ("source", "r", |c| c.pearson_r),
];

/// The run's split mean of `score` (a mean over the split's contexts).
pub fn run_value(r: &RunRecord, split: &str, score: Score) -> Option<f64> {
    split_mean(&r.scores, split, score).map(|(m, _, _)| m)
}

/// The envs of `groups`, in their order (groups come env by env from [`group`]).
pub fn envs(groups: &[Group]) -> Vec<&str> {
    let mut e: Vec<&str> = groups.iter().map(|g| g.env.as_str()).collect();
    e.dedup();
    e
}

/// Mean ± std over the group's runs of their split means.
pub fn group_stat(runs: &[RunRecord], g: &Group, split: &str, score: Score) -> Option<Stat> {
    let v: Vec<f64> = g
        .runs
        .iter()
        .filter_map(|&i| run_value(&runs[i], split, score))
        .collect();
    Stat::of(&v)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::irl::run::RunSpec;

    fn record(
        method: Method,
        seed: u64,
        digest: Option<&str>,
        edit: fn(&mut TrainConfig),
    ) -> RunRecord {
        let mut config = TrainConfig::preset("quick").unwrap();
        config.run.seed = seed;
        if method == Method::Sfm {
            config.sfm = Some(SfmConfig::default());
        }
        edit(&mut config);
        RunRecord {
            dir: format!("runs/{}-s{seed}", method.key()).into(),
            name: format!("{}-s{seed}", method.key()),
            spec: RunSpec {
                method,
                env: "halfcheetah".into(),
                demos: "assets/demos/halfcheetah".into(),
                contexts: None,
                oracle_cache: None,
                demos_sha256: digest.map(str::to_string),
            },
            config,
            rows: vec![],
            oracle: None,
            scores: vec![],
            provenance: vec![],
        }
    }

    /// A baseline's row is not labelled by ConTraIRL's `[encoder]` keys it never reads, nor
    /// by its own section's defaults, nor by a demo digest that an older run did not record.
    #[test]
    fn baselines_are_labelled_only_by_what_they_read() {
        let old_defaults = |c: &mut TrainConfig| c.encoder.learner_window = 4000;
        let runs = vec![
            record(Method::Contrairl, 0, None, |_| {}),
            record(Method::CAirl, 0, Some("039cf1786d1d8a5d"), old_defaults),
            record(Method::CAirl, 1, Some("039cf1786d1d8a5d"), |_| {}),
            record(Method::Sfm, 0, Some("039cf1786d1d8a5d"), |_| {}),
            record(Method::Contrairl, 1, None, |c| c.encoder.state_noise = 0.0),
        ];
        let (groups, _) = group(&runs);
        let rows: Vec<(String, usize)> = groups.iter().map(|g| (g.title(), g.runs.len())).collect();
        assert_eq!(
            rows,
            [
                ("ConTraIRL".to_string(), 1),
                ("ConTraIRL encoder.state_noise=0.0".to_string(), 1),
                ("C-AIRL".to_string(), 2),
                ("SFM".to_string(), 1),
            ]
        );
    }

    /// An optional key set in one group and unset in another of the same section labels the
    /// group that sets it; the reading column names each group's actor and budget.
    #[test]
    fn an_optional_key_set_in_one_group_labels_it() {
        let td3 = |c: &mut TrainConfig| {
            c.sfm.as_mut().unwrap().actor = crate::irl::methods::sfm::SfmActor::Td3;
        };
        let td3_batch = |c: &mut TrainConfig| {
            let s = c.sfm.as_mut().unwrap();
            s.actor = crate::irl::methods::sfm::SfmActor::Td3;
            s.batch = Some(1024);
        };
        let runs = vec![
            record(Method::Sfm, 0, None, td3),
            record(Method::Sfm, 0, None, td3_batch),
            record(Method::Sfm, 0, None, |_| {}),
        ];
        let (groups, _) = group(&runs);
        let rows: Vec<(String, String)> = groups
            .iter()
            .map(|g| (g.title(), super::super::table::reading(&runs, g)))
            .collect();
        assert_eq!(rows.len(), 3);
        assert!(
            rows[0].0 == "SFM" && rows[0].1.contains("SAC on ŵᵀφ"),
            "{rows:?}"
        );
        assert!(
            rows[1].0 == "SFM sfm.actor=td3" && rows[1].1.contains("TD3 on SF critics [256, 256];"),
            "{rows:?}"
        );
        assert!(
            rows[2].0 == "SFM sfm.actor=td3, sfm.batch=1024" && rows[2].1.contains("batch 1024"),
            "{rows:?}"
        );
    }

    #[test]
    fn labels_show_f32_keys_short_and_leave_the_rest() {
        assert_eq!(pretty("0.20000000298023224"), "0.2");
        assert_eq!(pretty("1.0"), "1.0");
        assert_eq!(pretty("0.1"), "0.1");
        assert_eq!(pretty("4000"), "4000");
        assert_eq!(pretty("balanced"), "balanced");
        assert_eq!(pretty("[64, 64]"), "[64, 64]");
    }
}
