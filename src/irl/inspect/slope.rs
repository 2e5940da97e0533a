//! Does the learned reward have a slope? In every context the expert policy is degraded
//! step by step — at level p each action is uniform-random with probability p — and each
//! level's episodes are scored by their ground-truth and learned returns. A reward SAC can
//! climb rises steadily as p falls; a sharp expert detector stays flat until p ≈ 0.
//! Method-agnostic: the learned return of an episode comes in as a closure.

use crate::algo::episodes::record_mixed;
use crate::envs::{ContextTable, Env, Split};
use crate::stats::mean_std;

use crate::stats::pearson;

/// `(context id, raw observation, action out)`: the undegraded policy of every context.
pub type ContextPolicy<'a> = dyn Fn(usize, &[f64], &mut [f32]) + Sync + 'a;

/// The default degradation levels p (share of uniform-random actions), expert first.
pub const DEFAULT_LEVELS: [f64; 5] = [0.0, 0.25, 0.5, 0.75, 1.0];

/// One context's curve: per level, the mean ground-truth return and the mean per-step
/// learned reward of its episodes.
#[derive(Clone, Debug, PartialEq)]
pub struct SlopeCurve {
    pub context: String,
    pub split: Split,
    /// `(L,)` ground-truth return, mean over the level's episodes.
    pub ground_truth: Vec<f64>,
    /// `(L,)` learned reward per step, mean over the level's episodes.
    pub learned_per_step: Vec<f64>,
    /// Pearson r of (learned return, ground-truth return) over all of the context's episodes.
    pub r: Option<f64>,
}

impl SlopeCurve {
    /// Whether the learned reward per step falls strictly from each level to the next.
    pub fn monotone(&self) -> bool {
        self.learned_per_step.windows(2).all(|w| w[0] > w[1])
    }
}

/// The curves of every context at `levels`.
#[derive(Clone, Debug, PartialEq)]
pub struct Slope {
    pub levels: Vec<f64>,
    pub curves: Vec<SlopeCurve>,
}

/// Checks that every level is a probability.
pub fn validate_levels(levels: &[f64]) -> anyhow::Result<()> {
    anyhow::ensure!(
        !levels.is_empty(),
        "the slope view needs at least one level"
    );
    for &p in levels {
        anyhow::ensure!(
            (0.0..=1.0).contains(&p),
            "slope level {p} is not a share of random actions in [0, 1]"
        );
    }
    Ok(())
}

/// Records `episodes` episodes per context and level with `expert_act(context id)` as the
/// undegraded policy (reset seeds from `seed`, the same for every level), and scores each
/// with `learned_return(context id, obs (T+1, obs_dim)) -> (learned return, steps)`.
pub fn measure(
    table: &ContextTable,
    expert_act: &ContextPolicy,
    learned_return: &mut dyn FnMut(usize, &[f32]) -> anyhow::Result<f64>,
    levels: &[f64],
    episodes: usize,
    seed: u64,
) -> anyhow::Result<Slope> {
    validate_levels(levels)?;
    anyhow::ensure!(
        episodes >= 1,
        "the slope view needs at least one episode per level"
    );
    let env_model = Env::load_model(table.env)?;
    let mut curves = Vec::with_capacity(table.contexts.len());
    for c in &table.contexts {
        let make_env = |s: u64| Env::for_context(table, c, env_model.clone(), s);
        let act = |o: &[f64], a: &mut [f32]| expert_act(c.id, o, a);
        let (mut gt, mut per_step, mut all_gt, mut all_learned) =
            (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        for &p in levels {
            let (mut g, mut l) = (Vec::new(), Vec::new());
            for tr in record_mixed(&make_env, &act, p, episodes, seed)? {
                let ret = learned_return(c.id, &tr.obs)?;
                g.push(tr.ret());
                l.push(ret / tr.rewards.len().max(1) as f64);
                all_gt.push(tr.ret());
                all_learned.push(ret);
            }
            gt.push(mean_std(&g).0);
            per_step.push(mean_std(&l).0);
        }
        curves.push(SlopeCurve {
            context: c.name.clone(),
            split: c.split,
            ground_truth: gt,
            learned_per_step: per_step,
            r: pearson(&all_learned, &all_gt),
        });
    }
    Ok(Slope {
        levels: levels.to_vec(),
        curves,
    })
}

impl Slope {
    /// `context,split,level,ground_truth_return,learned_reward_per_step` rows.
    pub fn csv(&self) -> String {
        let mut s = String::from(
            "context,split,random_share,ground_truth_return,learned_reward_per_step\n",
        );
        for c in &self.curves {
            for (k, p) in self.levels.iter().enumerate() {
                s.push_str(&format!(
                    "{},{},{p},{},{}\n",
                    c.context, c.split, c.ground_truth[k], c.learned_per_step[k]
                ));
            }
        }
        s
    }

    /// A markdown table: per context and level "learned per step (ground-truth return)",
    /// the context's r and whether the learned reward falls at every level.
    pub fn markdown(&self) -> String {
        let mut s = String::from(
            "\n### Slope: the expert policy degraded by a share p of uniform-random actions\n\nEach cell: mean learned reward per step (mean ground-truth return). A reward SAC can climb falls at every step of p (\"monotone\").\n\n| context | split |",
        );
        for p in &self.levels {
            s.push_str(&format!(" p = {p} |"));
        }
        s.push_str(" r | monotone |\n|---|---|");
        s.push_str(&"---:|".repeat(self.levels.len() + 2));
        s.push('\n');
        for c in &self.curves {
            s.push_str(&format!("| {} | {} |", c.context, c.split));
            for k in 0..self.levels.len() {
                s.push_str(&format!(
                    " {:+.3} ({:.0}) |",
                    c.learned_per_step[k], c.ground_truth[k]
                ));
            }
            let r = c.r.map_or("n/a".to_string(), |r| format!("{r:+.2}"));
            s.push_str(&format!(
                " {r} | {} |\n",
                if c.monotone() { "yes" } else { "no" }
            ));
        }
        let mono = self.curves.iter().filter(|c| c.monotone()).count();
        s.push_str(&format!(
            "\nMonotone in {mono} of {} contexts.\n",
            self.curves.len()
        ));
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn curve(learned: &[f64]) -> SlopeCurve {
        SlopeCurve {
            context: "swimmer/joint-1/forward".into(),
            split: Split::Target,
            ground_truth: vec![0.0; learned.len()],
            learned_per_step: learned.to_vec(),
            r: Some(0.5),
        }
    }

    #[test]
    fn monotone_means_strictly_falling() {
        assert!(curve(&[0.9, 0.5, 0.1]).monotone());
        assert!(!curve(&[0.9, 0.9, 0.1]).monotone());
        assert!(!curve(&[0.9, 0.1, 0.2]).monotone());
    }

    #[test]
    fn levels_must_be_probabilities() {
        assert!(validate_levels(&DEFAULT_LEVELS).is_ok());
        let e = validate_levels(&[0.0, 1.5]).unwrap_err().to_string();
        assert!(e.contains("1.5"), "{e}");
        assert!(validate_levels(&[]).is_err());
    }

    #[test]
    fn tables_have_a_cell_per_level() {
        let s = Slope {
            levels: vec![0.0, 1.0],
            curves: vec![curve(&[0.8, -0.2])],
        };
        let md = s.markdown();
        assert!(md.contains("| p = 0 | p = 1 |"), "{md}");
        assert!(md.contains("+0.800 (0)"), "{md}");
        assert!(md.contains("Monotone in 1 of 1"), "{md}");
        assert_eq!(s.csv().lines().count(), 3);
    }
}
