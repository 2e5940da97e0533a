//! Factor-label noise (paper Sec. 5.2, "Effect of noise in factor labels", Fig. noise_performance):
//! `run.label_noise = p` corrupts a fraction p of the expert states' factor labels before any
//! method sees the pool, so ConTraIRL and C-AIRL read the same noisy labels.
//!
//! ```text
//! state level, each factor on its own:
//!   D ⊂ states, |D| = round(p · S), uniform without replacement:  d_i ← d′ ≠ d_i  (i ∈ D)
//!   G ⊂ states, |G| = round(p · S), drawn independently of D:     g_i ← g′ ≠ g_i  (i ∈ G)
//!   context_i ← the table's context (d_i, g_i)      (a state in D ∩ G has both labels wrong)
//! d′ (g′) uniform over the other values that form a context of the table with the state's
//! other label; ChaCha8 seeded from the run seed (its own stream); p = 0 draws nothing.
//! `run.label_noise_into = "sources"`: d′ (g′) only where the new context is a source
//! context, D (G) drawn among the states that have such a value.
//! ```
//!
//! State level rather than trajectory level: a target context holds one partial trajectory,
//! so trajectory-level noise would flip a target wholly or not at all, and the rate could only
//! move in steps of one trajectory. The states keep their observations, phases and successors
//! (C-AIRL's transitions); only what the method is told about them changes. Evaluation, the
//! probe and the scores use the true contexts.

use rand::seq::index::sample;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::expert_pool::ExpertPool;
use crate::envs::{ContextTable, Split};
use serde::{Deserialize, Serialize};

/// Where `run.label_noise` may move a state (`irl::protocol::label_noise`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LabelNoiseInto {
    /// Any other value of the factor that forms a context of the table (the first reading):
    /// a 201-state target receives ≈ 10k·p states of the sources (HalfCheetah).
    #[default]
    Any,
    /// Only values whose new context is a source context: no state is relabelled into a
    /// target (a target's own states may still be relabelled away); states with no such
    /// value keep their labels, and the round(p·S) relabelled are drawn among the others.
    Sources,
}

/// How many labels were corrupted.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Corrupted {
    /// States of the pool.
    pub states: usize,
    /// Dynamics labels replaced (`round(p · states)`).
    pub dynamics: usize,
    /// Goal labels replaced (`round(p · states)`).
    pub goal: usize,
}

/// The RNG of the label noise of a run with `seed` (apart from every other stream).
fn noise_rng(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed ^ 0x1ABE_1000_0000_0000)
}

/// Labels `k` wrong in `labels` (one per state), each replaced by a uniform draw among
/// `candidates(state, label)` (the other values allowed for that state).
fn corrupt_factor(
    labels: &mut [u32],
    k: usize,
    rng: &mut ChaCha8Rng,
    candidates: impl Fn(usize, u32) -> Vec<u32>,
    factor: &str,
    only_eligible: bool,
) -> anyhow::Result<usize> {
    // `Sources`: drawn among the states that have a candidate (`Any`: among all, as before)
    let chosen: Vec<usize> = if only_eligible {
        let eligible: Vec<usize> = (0..labels.len())
            .filter(|&i| !candidates(i, labels[i]).is_empty())
            .collect();
        sample(rng, eligible.len(), k.min(eligible.len()))
            .into_iter()
            .map(|j| eligible[j])
            .collect()
    } else {
        sample(rng, labels.len(), k).into_vec()
    };
    let changed = chosen.len();
    for i in chosen {
        let other = candidates(i, labels[i]);
        anyhow::ensure!(
            !other.is_empty(),
            "run.label_noise: {factor} label {} has no other value that forms a context of the table",
            labels[i]
        );
        labels[i] = other[rng.gen_range(0..other.len())];
    }
    Ok(changed)
}

/// Corrupts a fraction `p` of the dynamics and of the goal labels of `pool` (see the module
/// header), with `context` and `rows_of_context` following the new labels. `p = 0` leaves the
/// pool untouched and draws nothing.
pub fn corrupt(
    pool: &mut ExpertPool,
    table: &ContextTable,
    p: f64,
    into: LabelNoiseInto,
    seed: u64,
) -> anyhow::Result<Corrupted> {
    let states = pool.len();
    if p == 0.0 {
        return Ok(Corrupted {
            states,
            ..Corrupted::default()
        });
    }
    anyhow::ensure!(
        (0.0..1.0).contains(&p),
        "run.label_noise = {p} must be in [0, 1)"
    );
    // (d, g) → context id, for pairs in the table
    let (nd, ng) = (table.dynamics.len(), table.goals.len());
    let mut id = vec![None; nd * ng];
    // the pairs a corrupted label may land on
    let mut allowed = vec![false; nd * ng];
    for c in &table.contexts {
        id[c.dynamics * ng + c.goal] = Some(c.id as u32);
        allowed[c.dynamics * ng + c.goal] = match into {
            LabelNoiseInto::Any => true,
            LabelNoiseInto::Sources => c.split == Split::Source,
        };
    }
    let only_eligible = into == LabelNoiseInto::Sources;
    let k = (p * states as f64).round() as usize;
    let mut rng = noise_rng(seed);
    let goal = pool.goal.clone();
    let dynamics_changed = corrupt_factor(
        &mut pool.dynamics,
        k,
        &mut rng,
        |i, d| {
            (0..nd as u32)
                .filter(|&v| v != d && allowed[v as usize * ng + goal[i] as usize])
                .collect()
        },
        "dynamics",
        only_eligible,
    )?;
    let dynamics = pool.dynamics.clone();
    let goal_changed = corrupt_factor(
        &mut pool.goal,
        k,
        &mut rng,
        |i, g| {
            (0..ng as u32)
                .filter(|&v| v != g && allowed[dynamics[i] as usize * ng + v as usize])
                .collect()
        },
        "goal",
        only_eligible,
    )?;
    for i in 0..states {
        pool.context[i] = id[pool.dynamics[i] as usize * ng + pool.goal[i] as usize]
            .expect("labels are drawn among the table's pairs");
    }
    for rows in &mut pool.rows_of_context {
        rows.clear();
    }
    for (i, &c) in pool.context.iter().enumerate() {
        pool.rows_of_context[c as usize].push(i);
    }
    if let Some(c) = table
        .contexts
        .iter()
        .find(|c| pool.rows_of_context[c.id].is_empty())
    {
        anyhow::bail!(
            "run.label_noise = {p} leaves context {} without expert states",
            c.name
        );
    }
    Ok(Corrupted {
        states,
        dynamics: dynamics_changed,
        goal: goal_changed,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::envs::EnvKind;
    use crate::irl::protocol::expert_pool::StateNorm;

    /// A pool of `per` states in every context of `table` (one observation value each).
    fn pool(table: &ContextTable, per: usize) -> ExpertPool {
        let m = table.contexts.len();
        let mut p = ExpertPool {
            obs_dim: 1,
            states: (0..m * per).map(|i| i as f32).collect(),
            context: Vec::new(),
            dynamics: Vec::new(),
            goal: Vec::new(),
            phase: Vec::new(),
            next: Vec::new(),
            norm: StateNorm {
                mean: vec![0.0],
                std: vec![1.0],
            },
            per_context: vec![per; m],
            rows_of_context: vec![Vec::new(); m],
        };
        for c in &table.contexts {
            for t in 0..per {
                p.rows_of_context[c.id].push(p.context.len());
                p.context.push(c.id as u32);
                p.dynamics.push(c.dynamics as u32);
                p.goal.push(c.goal as u32);
                p.phase.push(t as f32 / per as f32);
                p.next.push((t + 1 < per).then_some(p.next.len() + 1));
            }
        }
        p
    }

    fn labels(p: &ExpertPool) -> (Vec<u32>, Vec<u32>, Vec<u32>) {
        (p.context.clone(), p.dynamics.clone(), p.goal.clone())
    }

    #[test]
    fn the_stated_fraction_of_each_factor_is_wrong_and_contexts_follow_the_labels() {
        let table = ContextTable::builtin(EnvKind::HalfCheetah).unwrap();
        let clean = pool(&table, 100); // 12 contexts: 1200 states
        let mut noisy = clean.clone();
        let n = corrupt(&mut noisy, &table, 0.15, LabelNoiseInto::Any, 7).unwrap();
        assert_eq!((n.states, n.dynamics, n.goal), (1200, 180, 180));
        let wrong = |a: &[u32], b: &[u32]| a.iter().zip(b).filter(|(x, y)| x != y).count();
        assert_eq!(wrong(&clean.dynamics, &noisy.dynamics), 180);
        assert_eq!(wrong(&clean.goal, &noisy.goal), 180);
        for i in 0..noisy.len() {
            let c = &table.contexts[noisy.context[i] as usize];
            assert_eq!(
                (c.dynamics as u32, c.goal as u32),
                (noisy.dynamics[i], noisy.goal[i])
            );
            assert!(noisy.rows_of_context[c.id].contains(&i));
        }
        let rows: usize = noisy.rows_of_context.iter().map(Vec::len).sum();
        assert_eq!(rows, 1200);
        // the states themselves, phases and successors are untouched
        assert_eq!(noisy.states, clean.states);
        assert_eq!(noisy.phase, clean.phase);
        assert_eq!(noisy.next, clean.next);
        // a small fraction rounds to the nearest state count
        let mut few = clean.clone();
        assert_eq!(
            corrupt(&mut few, &table, 0.001, LabelNoiseInto::Any, 7)
                .unwrap()
                .dynamics,
            1
        );
    }

    #[test]
    fn into_sources_moves_no_state_into_a_target() {
        let table = ContextTable::builtin(EnvKind::HalfCheetah).unwrap();
        let clean = pool(&table, 100);
        let mut noisy = clean.clone();
        let n = corrupt(&mut noisy, &table, 0.15, LabelNoiseInto::Sources, 7).unwrap();
        // every HalfCheetah state has a source context one factor away
        assert_eq!((n.dynamics, n.goal), (180, 180));
        let wrong = |a: &[u32], b: &[u32]| a.iter().zip(b).filter(|(x, y)| x != y).count();
        assert_eq!(wrong(&clean.dynamics, &noisy.dynamics), 180);
        assert_eq!(wrong(&clean.goal, &noisy.goal), 180);
        for c in table.contexts.iter().filter(|c| c.split == Split::Target) {
            let had = &clean.rows_of_context[c.id];
            assert!(
                noisy.rows_of_context[c.id].iter().all(|i| had.contains(i)),
                "{}: received states",
                c.name
            );
        }
        // the default still moves states into targets
        let mut any = clean.clone();
        corrupt(&mut any, &table, 0.15, LabelNoiseInto::Any, 7).unwrap();
        let gained: usize = table
            .contexts
            .iter()
            .filter(|c| c.split == Split::Target)
            .map(|c| {
                let had = &clean.rows_of_context[c.id];
                any.rows_of_context[c.id]
                    .iter()
                    .filter(|i| !had.contains(i))
                    .count()
            })
            .sum();
        assert!(gained > 0);
    }

    #[test]
    fn the_noise_is_fixed_by_the_seed() {
        let table = ContextTable::builtin(EnvKind::Swimmer).unwrap();
        let clean = pool(&table, 50);
        let run = |seed| {
            let mut p = clean.clone();
            corrupt(&mut p, &table, 0.1, LabelNoiseInto::Any, seed).unwrap();
            labels(&p)
        };
        assert_eq!(run(3), run(3));
        assert_ne!(run(3), run(4));
    }

    #[test]
    fn zero_noise_leaves_the_pool_as_it_is() {
        let table = ContextTable::builtin(EnvKind::Swimmer).unwrap();
        let clean = pool(&table, 20);
        let mut p = clean.clone();
        let n = corrupt(&mut p, &table, 0.0, LabelNoiseInto::Any, 1).unwrap();
        assert_eq!((n.dynamics, n.goal), (0, 0));
        assert_eq!(labels(&p), labels(&clean));
        assert_eq!(p.rows_of_context, clean.rows_of_context);
    }
}
