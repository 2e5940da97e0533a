//! A fixed probe of the learned reward, independent of how far SAC got: in every context,
//! episodes of three kinds of behaviour — expert trajectories from the demo files (for a
//! target context only those never given to training: all but trajectory 0), a uniform-random
//! policy, and the run's learner policy — each scored by its ground-truth return and by its
//! return under the learned reward (Eq. 6). Pearson r over these episodes says whether the
//! learned reward orders behaviour the way the true reward does.

use crate::algo::episodes::{mean_std, record, record_uniform};
use crate::algo::sac::SacPolicy;
use crate::data::demos::DemoSet;
use crate::engine::Backend;
use crate::envs::{ContextTable, Env, Split};

use super::eval::{learned_return, pearson};
use super::expert_data::StateNorm;
use super::model::ContraModel;

/// One probed episode.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct ProbeEpisode {
    pub context: String,
    pub split: Split,
    /// `expert`, `random` or `learner`.
    pub behaviour: &'static str,
    pub steps: usize,
    pub ground_truth_return: f64,
    pub learned_return: f64,
}

/// Probes every context: up to `expert_episodes` expert trajectories (held out for targets),
/// `episodes` random-policy and `episodes` learner episodes (`policies[context id]`).
#[allow(clippy::too_many_arguments)]
pub fn probe<B: Backend>(
    b: &B,
    model: &mut ContraModel<B>,
    norm: &StateNorm,
    table: &ContextTable,
    demos: &[DemoSet],
    policies: &[SacPolicy],
    expert_episodes: usize,
    episodes: usize,
    seed: u64,
) -> anyhow::Result<Vec<ProbeEpisode>> {
    let o = table.env.obs_dim();
    let env_model = Env::load_model(table.env)?;
    let mut out = Vec::new();
    for c in &table.contexts {
        let (d, g) = (c.dynamics as u32, c.goal as u32);
        let skip = usize::from(c.split == Split::Target);
        let mut push = |behaviour, obs: &[f32], gt: f64, model: &mut ContraModel<B>| {
            let lr = learned_return(b, model, norm, obs, o, d, g)?;
            out.push(ProbeEpisode {
                context: c.name.clone(),
                split: c.split,
                behaviour,
                steps: obs.len() / o - 1,
                ground_truth_return: gt,
                learned_return: lr,
            });
            anyhow::Ok(())
        };
        for tr in demos[c.id]
            .trajectories
            .iter()
            .skip(skip)
            .take(expert_episodes)
        {
            push("expert", &tr.obs, tr.ret(), model)?;
        }
        let make_env = |s: u64| Env::for_context(table, c, env_model.clone(), s);
        for tr in record_uniform(&make_env, episodes, seed ^ ((c.id as u64) << 32))? {
            push("random", &tr.obs, tr.ret(), model)?;
        }
        let policy = &policies[c.id];
        let act = |x: &[f64], a: &mut [f32]| policy.act(x, a);
        for tr in record(&make_env, &act, episodes, seed)? {
            push("learner", &tr.obs, tr.ret(), model)?;
        }
    }
    Ok(out)
}

/// Markdown: mean per-step learned reward per context and behaviour, then Pearson r.
pub fn markdown(episodes: &[ProbeEpisode], table: &ContextTable) -> String {
    let mut s = String::from(
        "\n### Reward probe (mean per-step learned reward; expert episodes of target contexts are held out)\n\n| context | split | expert | random | learner |\n|---|---|---:|---:|---:|\n",
    );
    for c in &table.contexts {
        let cell = |beh: &str| {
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
            cell("expert"),
            cell("random"),
            cell("learner")
        ));
    }
    let r = |f: &dyn Fn(&ProbeEpisode) -> bool| {
        let (x, y): (Vec<f64>, Vec<f64>) = episodes
            .iter()
            .filter(|e| f(e))
            .map(|e| (e.learned_return, e.ground_truth_return))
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
