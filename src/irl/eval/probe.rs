//! A fixed probe of the learned reward, independent of how far SAC got: in every context,
//! episodes of three kinds of behaviour — expert trajectories from the demo files (for a
//! target context only those never given to training: all but trajectory 0), a uniform-random
//! policy, and the run's learner policy — each scored by its ground-truth return and by its
//! return under the learned reward (any method). Pearson r over these episodes says whether the
//! learned reward orders behaviour the way the true reward does.

use crate::algo::episodes::{record, record_uniform};
use crate::algo::sac::SacPolicy;
use crate::data::demos::{DemoSet, Trajectory};
use crate::engine::Backend;
use crate::envs::{ContextTable, Env, Split};
use crate::stats::mean_std;

use crate::irl::eval::{shifted_return, LearnedScorer};
use crate::stats::pearson;

/// Which kind of behaviour produced an episode.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Behaviour {
    /// A demo trajectory (held out for target contexts).
    Expert,
    /// Actions uniform in [−1, 1].
    Random,
    /// The run's SAC policy of the context.
    Learner,
}

impl Behaviour {
    pub const ALL: [Behaviour; 3] = [Behaviour::Expert, Behaviour::Random, Behaviour::Learner];
}

impl std::fmt::Display for Behaviour {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Behaviour::Expert => "expert",
            Behaviour::Random => "random",
            Behaviour::Learner => "learner",
        })
    }
}

/// One recorded episode of the probe, before scoring.
#[derive(Clone, Debug)]
pub struct ProbeTrajectory {
    /// Context id (index into the table).
    pub context: usize,
    pub behaviour: Behaviour,
    /// Raw states `(T+1, obs_dim)`.
    pub obs: Vec<f32>,
    pub ground_truth_return: f64,
}

/// One probed episode.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct ProbeEpisode {
    pub context: String,
    pub split: Split,
    pub behaviour: Behaviour,
    pub steps: usize,
    pub ground_truth_return: f64,
    pub learned_return: f64,
}

/// Records the probe's episodes in every context, in table order: up to `expert_episodes`
/// expert trajectories (for a target context only held-out ones: all but trajectory 0, the
/// only one whose prefix training saw), then `episodes` uniform-random-policy and `episodes`
/// learner episodes (`policies[context id]`), reset seeds from `seed`.
pub fn collect(
    table: &ContextTable,
    demos: &[DemoSet],
    policies: &[SacPolicy],
    expert_episodes: usize,
    episodes: usize,
    seed: u64,
) -> anyhow::Result<Vec<ProbeTrajectory>> {
    let env_model = Env::load_model(table.env)?;
    let mut out = Vec::new();
    for c in &table.contexts {
        let mut push = |behaviour, tr: &Trajectory| {
            out.push(ProbeTrajectory {
                context: c.id,
                behaviour,
                obs: tr.obs.clone(),
                ground_truth_return: tr.ret(),
            })
        };
        let skip = usize::from(c.split == Split::Target);
        for tr in demos[c.id]
            .trajectories
            .iter()
            .skip(skip)
            .take(expert_episodes)
        {
            push(Behaviour::Expert, tr);
        }
        let make_env = |s: u64| Env::for_context(table, c, env_model.clone(), s);
        // each random episode draws from its own RNG: independent of thread scheduling
        for tr in record_uniform(&make_env, episodes, seed ^ ((c.id as u64) << 32))? {
            push(Behaviour::Random, &tr);
        }
        let policy = &policies[c.id];
        let act = |x: &[f64], a: &mut [f32]| policy.act(x, a);
        for tr in record(&make_env, &act, episodes, seed)? {
            push(Behaviour::Learner, &tr);
        }
    }
    Ok(out)
}

/// Scores recorded episodes: ground-truth return and learned return (the learned reward
/// summed, under the episode's own context).
pub fn score<B: Backend>(
    scorer: &mut LearnedScorer<'_, B>,
    trajectories: &[ProbeTrajectory],
) -> anyhow::Result<Vec<ProbeEpisode>> {
    let table = scorer.table;
    let o = table.env.obs_dim();
    trajectories
        .iter()
        .map(|tr| {
            let c = &table.contexts[tr.context];
            Ok(ProbeEpisode {
                context: c.name.clone(),
                split: c.split,
                behaviour: tr.behaviour,
                steps: tr.obs.len() / o - 1,
                ground_truth_return: tr.ground_truth_return,
                learned_return: scorer.ret(&tr.obs, c)?,
            })
        })
        .collect()
}

/// Probes every context: [`collect`] then [`score`].
pub fn probe<B: Backend>(
    scorer: &mut LearnedScorer<'_, B>,
    demos: &[DemoSet],
    policies: &[SacPolicy],
    expert_episodes: usize,
    episodes: usize,
    seed: u64,
) -> anyhow::Result<Vec<ProbeEpisode>> {
    let table = scorer.table;
    let trajectories = collect(table, demos, policies, expert_episodes, episodes, seed)?;
    score(scorer, &trajectories)
}

/// Markdown: mean per-step learned reward per context and behaviour (the model's own), then
/// Pearson r of learned vs true return, the learned return shifted by `shift`
/// (`run.reward_shift`, [`shifted_return`]) like training's evaluation.
pub fn markdown(episodes: &[ProbeEpisode], table: &ContextTable, shift: f32) -> String {
    let mut s = String::from(
        "\n### Reward probe (mean per-step learned reward; expert episodes of target contexts are held out)\n\n| context | split | expert | random | learner |\n|---|---|---:|---:|---:|\n",
    );
    for c in &table.contexts {
        let cell = |beh: Behaviour| {
            let v: Vec<f64> = episodes
                .iter()
                .filter(|e| e.context == c.name && e.behaviour == beh)
                .map(|e| e.learned_return / e.steps.max(1) as f64)
                .collect();
            if v.is_empty() {
                "n/a".to_string()
            } else {
                format!("{:+.3}", mean_std(&v).0)
            }
        };
        s.push_str(&format!(
            "| {} | {} | {} | {} | {} |\n",
            c.name,
            c.split,
            cell(Behaviour::Expert),
            cell(Behaviour::Random),
            cell(Behaviour::Learner)
        ));
    }
    let r = |f: &dyn Fn(&ProbeEpisode) -> bool| {
        let (x, y): (Vec<f64>, Vec<f64>) = episodes
            .iter()
            .filter(|e| f(e))
            .map(|e| {
                let learned = shifted_return(e.learned_return, e.steps, shift);
                (learned, e.ground_truth_return)
            })
            .unzip();
        pearson(&x, &y)
            .map(|v| format!("{v:.3} ({} episodes)", x.len()))
            .unwrap_or_else(|| "n/a".into())
    };
    s.push_str(&format!(
        "\nPearson r, learned vs ground-truth return over the probe episodes: target contexts {}; source contexts {}; all {}.\n",
        r(&|e| e.split == Split::Target),
        r(&|e| e.split == Split::Source),
        r(&|_| true),
    ));
    s
}
