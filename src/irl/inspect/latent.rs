//! Latent maps of a trained reward (the paper's latent-space figure): the
//! expert states of every context embedded by each of the method's abstractions (ConTraIRL:
//! Φ_d and Φ_g), projected to 2-D by PCA, and how much of each factor each space carries —
//! the leave-one-out k-NN accuracy of the dynamics, the goal and the context read off the
//! space. A factorised Φ_d should carry the dynamics and not the goal, Φ_g the reverse.
//!
//! PCA, not UMAP: the one current Rust UMAP crate (umap-rs 0.4.5, checked 2026-12) draws its
//! negative samples from an unseeded thread RNG in parallel (Hogwild) SGD, so a map would
//! differ on every run of `reward-check`; and the latents are 4-D unit vectors (the preset's
//! `latent = 4`), so two principal axes already show most of their variance (the share is
//! printed with every map).

use faer::{Mat, Side};

use crate::engine::Backend;
use crate::envs::{phase_of_step, ContextTable};

use crate::irl::eval::probe::{Behaviour, ProbeTrajectory};
use crate::irl::eval::LearnedScorer;

/// Neighbours of the k-NN readout.
pub const NEIGHBOURS: usize = 5;

/// One embedded expert state: its context (table id), factor ids and phase ψ.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Point {
    pub context: usize,
    pub dynamics: usize,
    pub goal: usize,
    pub phase: f32,
}

/// Which label a readout predicts.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Label {
    Dynamics,
    Goal,
    Context,
}

impl Label {
    pub const ALL: [Label; 3] = [Label::Dynamics, Label::Goal, Label::Context];

    pub fn name(self) -> &'static str {
        match self {
            Label::Dynamics => "dynamics",
            Label::Goal => "goal",
            Label::Context => "context",
        }
    }

    /// The label's value at `p`.
    pub fn of(self, p: &Point) -> usize {
        match self {
            Label::Dynamics => p.dynamics,
            Label::Goal => p.goal,
            Label::Context => p.context,
        }
    }
}

/// One abstraction's map: the 2-D projection of every point and its readouts.
#[derive(Clone, Debug, PartialEq)]
pub struct SpaceMap {
    pub name: &'static str,
    /// `(n, 2)`: the first two principal coordinates of the unit latents.
    pub xy: Vec<[f32; 2]>,
    /// Share of the latents' variance on the two axes.
    pub explained: f64,
    /// Leave-one-out k-NN accuracy of each [`Label::ALL`] on the unit latents.
    pub accuracy: [f64; 3],
}

/// The maps of every abstraction of one run, over the same points.
#[derive(Clone, Debug, PartialEq)]
pub struct LatentMaps {
    pub points: Vec<Point>,
    pub spaces: Vec<SpaceMap>,
    /// Majority-class share of each [`Label::ALL`]: what a readout gets without information.
    pub chance: [f64; 3],
    pub dynamics_names: Vec<String>,
    pub goal_names: Vec<String>,
    pub context_names: Vec<String>,
}

/// Every `stride`-th state after the reset (s′ of the reward's rows, t = 1..T) of the expert
/// trajectories, at most `per_context` per context: raw states `(n, obs)` and their points.
pub fn expert_points(
    table: &ContextTable,
    trajectories: &[ProbeTrajectory],
    per_context: usize,
) -> (Vec<f32>, Vec<Point>) {
    let o = table.env.obs_dim();
    let (mut states, mut points) = (Vec::new(), Vec::new());
    for c in &table.contexts {
        let experts: Vec<&ProbeTrajectory> = trajectories
            .iter()
            .filter(|t| t.context == c.id && t.behaviour == Behaviour::Expert)
            .collect();
        let total: usize = experts.iter().map(|t| t.obs.len() / o - 1).sum();
        let stride = total.div_ceil(per_context.max(1)).max(1);
        let mut k = 0usize;
        for tr in experts {
            for t in 1..tr.obs.len() / o {
                if k.is_multiple_of(stride) {
                    states.extend_from_slice(&tr.obs[t * o..(t + 1) * o]);
                    points.push(Point {
                        context: c.id,
                        dynamics: c.dynamics,
                        goal: c.goal,
                        phase: phase_of_step(t),
                    });
                }
                k += 1;
            }
        }
    }
    (states, points)
}

/// Rows of `z: (n, k)` scaled to unit length (the sphere Eq. 6 compares on); a zero row stays 0.
pub fn unit_rows(z: &[f32], k: usize) -> Vec<f64> {
    z.chunks(k)
        .flat_map(|r| {
            let n = r.iter().map(|&x| (x as f64).powi(2)).sum::<f64>().sqrt();
            let s = if n > 0.0 { 1.0 / n } else { 0.0 };
            r.iter().map(move |&x| x as f64 * s)
        })
        .collect()
}

/// The first two principal coordinates `(n, 2)` of `x: (n, k)` and the share of the variance
/// they hold (a space with k = 1 gets 0 as its second coordinate).
pub fn pca2(x: &[f64], k: usize) -> anyhow::Result<(Vec<[f32; 2]>, f64)> {
    let n = x.len() / k;
    anyhow::ensure!(n >= 2, "a latent map needs at least 2 states, got {n}");
    let mean: Vec<f64> = (0..k)
        .map(|j| x.iter().skip(j).step_by(k).sum::<f64>() / n as f64)
        .collect();
    let cov = Mat::<f64>::from_fn(k, k, |a, b| {
        x.chunks(k)
            .map(|r| (r[a] - mean[a]) * (r[b] - mean[b]))
            .sum::<f64>()
            / (n - 1) as f64
    });
    let eig = cov
        .self_adjoint_eigen(Side::Lower)
        .map_err(|e| anyhow::anyhow!("PCA of the latents failed: {e:?}"))?;
    // eigenvalues ascending: the last two columns are the principal axes
    let values: Vec<f64> = (0..k).map(|j| eig.S()[j].max(0.0)).collect();
    let total: f64 = values.iter().sum();
    let axes: Vec<usize> = (0..k).rev().take(2).collect();
    let u = eig.U();
    let xy = x
        .chunks(k)
        .map(|r| {
            let mut p = [0.0f32; 2];
            for (slot, &j) in axes.iter().enumerate() {
                p[slot] = (0..k).map(|a| (r[a] - mean[a]) * u[(a, j)]).sum::<f64>() as f32;
            }
            p
        })
        .collect();
    let held: f64 = axes.iter().map(|&j| values[j]).sum();
    Ok((xy, if total > 0.0 { held / total } else { 1.0 }))
}

/// The `neighbours` nearest other rows of every row of `x: (n, k)` (Euclidean; on unit rows
/// the same order as cosine; ties to the lower index): `(n, neighbours)` row indices.
pub fn nearest(x: &[f64], k: usize, neighbours: usize) -> Vec<usize> {
    let n = x.len() / k;
    let nn = neighbours.min(n.saturating_sub(1));
    let mut out = Vec::with_capacity(n * nn);
    let mut dist: Vec<(f64, usize)> = Vec::with_capacity(n);
    for i in 0..n {
        if nn == 0 {
            break;
        }
        let xi = &x[i * k..(i + 1) * k];
        dist.clear();
        dist.extend((0..n).filter(|&j| j != i).map(|j| {
            let d: f64 = xi
                .iter()
                .zip(&x[j * k..(j + 1) * k])
                .map(|(a, b)| (a - b) * (a - b))
                .sum();
            (d, j)
        }));
        dist.select_nth_unstable_by(nn - 1, |a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        out.extend(dist[..nn].iter().map(|&(_, j)| j));
    }
    out
}

/// Leave-one-out accuracy of the majority vote of each row's neighbours (`nearest: (n, nn)`,
/// from [`nearest`]) for `labels: (n,)`; a tie goes to the smaller label.
pub fn vote_accuracy(nearest: &[usize], labels: &[usize]) -> f64 {
    let n = labels.len();
    if n == 0 || nearest.is_empty() {
        return 0.0;
    }
    let nn = nearest.len() / n;
    let classes = labels.iter().max().map_or(0, |&m| m + 1);
    let mut votes = vec![0usize; classes];
    let mut right = 0usize;
    for (i, row) in nearest.chunks(nn).enumerate() {
        votes.iter_mut().for_each(|v| *v = 0);
        row.iter().for_each(|&j| votes[labels[j]] += 1);
        let best = (0..classes).max_by_key(|&c| (votes[c], std::cmp::Reverse(c)));
        right += usize::from(best == Some(labels[i]));
    }
    right as f64 / n as f64
}

/// Share of the most frequent label.
pub fn majority_share(labels: &[usize]) -> f64 {
    let classes = labels.iter().max().map_or(0, |&m| m + 1);
    let mut count = vec![0usize; classes];
    labels.iter().for_each(|&l| count[l] += 1);
    count.into_iter().max().unwrap_or(0) as f64 / labels.len().max(1) as f64
}

/// The maps of `model`'s abstractions on up to `per_context` expert states per context;
/// `None` for a method without abstractions.
pub fn measure<B: Backend>(
    scorer: &mut LearnedScorer<'_, B>,
    trajectories: &[ProbeTrajectory],
    per_context: usize,
) -> anyhow::Result<Option<LatentMaps>> {
    let table = scorer.table;
    let (mut states, points) = expert_points(table, trajectories, per_context);
    anyhow::ensure!(
        points.len() >= 2,
        "no expert states to embed: the probe collected {} expert states",
        points.len()
    );
    scorer.norm.apply(&mut states);
    let dynamics: Vec<u32> = points.iter().map(|p| p.dynamics as u32).collect();
    let goal: Vec<u32> = points.iter().map(|p| p.goal as u32).collect();
    let spaces = scorer
        .model
        .abstractions(scorer.b, &states, &dynamics, &goal)?;
    if spaces.is_empty() {
        return Ok(None);
    }
    let labels: Vec<Vec<usize>> = Label::ALL
        .iter()
        .map(|l| points.iter().map(|p| l.of(p)).collect())
        .collect();
    let mut maps = Vec::new();
    for s in spaces {
        anyhow::ensure!(
            s.z.len() == points.len() * s.latent && s.z.iter().all(|x| x.is_finite()),
            "abstraction {} gave {} values for {} states of latent {} (or a non-finite one)",
            s.name,
            s.z.len(),
            points.len(),
            s.latent
        );
        let unit = unit_rows(&s.z, s.latent);
        let (xy, explained) = pca2(&unit, s.latent)?;
        let near = nearest(&unit, s.latent, NEIGHBOURS);
        let accuracy = [0, 1, 2].map(|i| vote_accuracy(&near, &labels[i]));
        maps.push(SpaceMap {
            name: s.name,
            xy,
            explained,
            accuracy,
        });
    }
    Ok(Some(LatentMaps {
        chance: [0, 1, 2].map(|i| majority_share(&labels[i])),
        points,
        spaces: maps,
        dynamics_names: table.dynamics.iter().map(|d| d.name.clone()).collect(),
        goal_names: table.goals.iter().map(|g| g.name.clone()).collect(),
        context_names: table.contexts.iter().map(|c| c.name.clone()).collect(),
    }))
}

impl LatentMaps {
    /// `space,context,dynamics,goal,phase,x,y`, one line per point and space.
    pub fn csv(&self) -> String {
        let mut s = String::from("space,context,dynamics,goal,phase,x,y\n");
        for m in &self.spaces {
            for (p, xy) in self.points.iter().zip(&m.xy) {
                s += &format!(
                    "{},{},{},{},{:.4},{:.6},{:.6}\n",
                    m.name,
                    self.context_names[p.context],
                    self.dynamics_names[p.dynamics],
                    self.goal_names[p.goal],
                    p.phase,
                    xy[0],
                    xy[1]
                );
            }
        }
        s
    }

    /// The readout table: per space, the k-NN accuracy of each label against chance.
    pub fn markdown(&self) -> String {
        let mut s = format!(
            "\n### What each abstraction encodes (latent maps: `latent.png`, `latent.csv`)\n\n\
             Expert states ({} in all, held out for target contexts) embedded by each space; \
             leave-one-out {NEIGHBOURS}-NN accuracy of each label read off the unit latents, \
             chance = the majority label's share. A factorised Φ_d should read the dynamics \
             and not the goal, Φ_g the reverse. PCA share = variance on the map's two axes.\n\n\
             | space | dynamics | goal | context | PCA share |\n|---|---:|---:|---:|---:|\n",
            self.points.len()
        );
        for m in &self.spaces {
            s += &format!(
                "| {} | {:.2} | {:.2} | {:.2} | {:.2} |\n",
                m.name, m.accuracy[0], m.accuracy[1], m.accuracy[2], m.explained
            );
        }
        s += &format!(
            "| chance | {:.2} | {:.2} | {:.2} | |\n",
            self.chance[0], self.chance[1], self.chance[2]
        );
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pca_finds_the_axes_of_an_elongated_cloud() {
        // points on the x axis (spread 10) with a little y (spread 1) and no z: the two axes
        // hold all the variance, the first one is x
        let x: Vec<f64> = (0..50)
            .flat_map(|i| {
                let t = i as f64 - 24.5;
                [t, 0.1 * t * (i % 2) as f64, 0.0]
            })
            .collect();
        let (xy, share) = pca2(&x, 3).unwrap();
        assert!((share - 1.0).abs() < 1e-9, "share {share}");
        let corr: f64 = xy
            .iter()
            .zip(x.chunks(3))
            .map(|(p, r)| p[0] as f64 * r[0])
            .sum();
        let norm: f64 = xy.iter().map(|p| (p[0] as f64).powi(2)).sum::<f64>().sqrt()
            * x.chunks(3).map(|r| r[0] * r[0]).sum::<f64>().sqrt();
        assert!(
            (corr.abs() / norm - 1.0).abs() < 1e-4,
            "first axis is not x"
        );
    }

    #[test]
    fn knn_reads_clusters_and_not_noise() {
        // two labels: `a` splits the clusters, `b` alternates inside each cluster
        let x: Vec<f64> = (0..40)
            .flat_map(|i| {
                let c = if i < 20 { 1.0 } else { -1.0 };
                [c + 0.01 * (i % 7) as f64, 0.01 * (i % 5) as f64]
            })
            .collect();
        let a: Vec<usize> = (0..40).map(|i| usize::from(i >= 20)).collect();
        let b: Vec<usize> = (0..40).map(|i| i % 2).collect();
        let near = nearest(&x, 2, 5);
        assert_eq!(vote_accuracy(&near, &a), 1.0);
        assert!(vote_accuracy(&near, &b) < 0.8);
        assert_eq!(majority_share(&a), 0.5);
    }

    #[test]
    fn unit_rows_have_length_one_and_zero_stays_zero() {
        let u = unit_rows(&[3.0, 4.0, 0.0, 0.0], 2);
        let want = [0.6, 0.8, 0.0, 0.0];
        assert!(
            u.iter().zip(want).all(|(a, b)| (a - b).abs() < 1e-12),
            "{u:?}"
        );
    }
}
