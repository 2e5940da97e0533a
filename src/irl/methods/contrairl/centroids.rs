//! Phase-binned expert abstraction buffers (paper Sec. 4.2, Eq. 4–5): for every factor value
//! v and phase ψ_k on a grid of `bins` points, the centroid of the latents of the expert
//! states of v whose phase lies within δ of ψ_k,
//! `z̄_v(ψ_k) = mean { Φ(s', v) : s' expert under v, |ψ(s') − ψ_k| < δ }`,
//! stored L2-normalised (the reward only takes cosines against it, Eq. 3).

/// Centroids of one latent space, `(groups, bins, dim)` row-major.
#[derive(Clone, Debug, PartialEq)]
pub struct PhaseCentroids {
    pub groups: usize,
    pub bins: usize,
    pub dim: usize,
    pub delta: f32,
    /// Unit vectors (zero where no expert state fell in the window).
    pub data: Vec<f32>,
    /// Expert states averaged into each `(group, bin)`.
    pub counts: Vec<u32>,
}

impl PhaseCentroids {
    /// From raw encoder outputs `z: (S, dim)` of expert states with factor ids `group: (S,)`
    /// and phases `phase: (S,)`.
    pub fn compute(
        z: &[f32],
        group: &[u32],
        phase: &[f32],
        groups: usize,
        bins: usize,
        dim: usize,
        delta: f32,
    ) -> Self {
        assert_eq!(z.len(), group.len() * dim);
        assert_eq!(group.len(), phase.len());
        let mut sum = vec![0.0f64; groups * bins * dim];
        let mut counts = vec![0u32; groups * bins];
        let step = 1.0 / (bins - 1) as f32;
        for ((row, &g), &psi) in z.chunks_exact(dim).zip(group).zip(phase) {
            let lo = (((psi - delta) / step).floor().max(0.0)) as usize;
            let hi = (((psi + delta) / step).ceil() as usize).min(bins - 1);
            for k in lo..=hi {
                if (k as f32 * step - psi).abs() < delta {
                    let cell = g as usize * bins + k;
                    counts[cell] += 1;
                    for (s, &v) in sum[cell * dim..(cell + 1) * dim].iter_mut().zip(row) {
                        *s += v as f64;
                    }
                }
            }
        }
        let mut data = vec![0.0f32; groups * bins * dim];
        for (cell, &n) in counts.iter().enumerate() {
            if n == 0 {
                continue;
            }
            let s = &sum[cell * dim..(cell + 1) * dim];
            let norm = s.iter().map(|v| v * v).sum::<f64>().sqrt();
            if norm > 1e-12 {
                for (d, &v) in data[cell * dim..(cell + 1) * dim].iter_mut().zip(s) {
                    *d = (v / norm) as f32;
                }
            }
        }
        PhaseCentroids {
            groups,
            bins,
            dim,
            delta,
            data,
            counts,
        }
    }

    /// Nearest grid point of phase ψ.
    pub fn bin(&self, psi: f32) -> usize {
        ((psi.clamp(0.0, 1.0) * (self.bins - 1) as f32).round() as usize).min(self.bins - 1)
    }

    /// `z̄_g(ψ)`, a unit vector (or zero).
    pub fn row(&self, group: u32, psi: f32) -> &[f32] {
        let cell = group as usize * self.bins + self.bin(psi);
        &self.data[cell * self.dim..(cell + 1) * self.dim]
    }

    /// Expert states averaged into `z̄_g(ψ)` (0: no expert state of `group` near ψ).
    pub fn count(&self, group: u32, psi: f32) -> u32 {
        self.counts[group as usize * self.bins + self.bin(psi)]
    }

    /// Appends `z̄_{g_i}(ψ_i)` of every sample to `out`, `(n, dim)`.
    pub fn gather_into(&self, groups: &[u32], phases: &[f32], out: &mut Vec<f32>) {
        for (&g, &p) in groups.iter().zip(phases) {
            out.extend_from_slice(self.row(g, p));
        }
    }

    /// `(group, bin)` cells no expert state reached (their reward term is 0).
    pub fn empty_cells(&self) -> usize {
        self.counts.iter().filter(|&&n| n == 0).count()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn centroids_average_the_phase_window_of_their_group_only() {
        // group 0: latent (1, 0) early, (0, 1) late; group 1: always (−1, 0).
        let mut z = Vec::new();
        let (mut g, mut p) = (Vec::new(), Vec::new());
        for t in 0..=100 {
            let psi = t as f32 / 100.0;
            z.extend_from_slice(if psi < 0.5 { &[2.0, 0.0] } else { &[0.0, 3.0] });
            g.push(0);
            p.push(psi);
            z.extend_from_slice(&[-1.0, 0.0]);
            g.push(1);
            p.push(psi);
        }
        let c = PhaseCentroids::compute(&z, &g, &p, 2, 11, 2, 0.05);
        assert_eq!(c.row(0, 0.1), &[1.0, 0.0]);
        assert_eq!(c.row(0, 0.9), &[0.0, 1.0]);
        assert_eq!(c.row(1, 0.5), &[-1.0, 0.0]);
        // ψ_k = 0.5 averages ψ ∈ (0.45, 0.55): 4 early states (2, 0) and 5 late ones (0, 3),
        // sum (8, 15), norm 17.
        let mid = c.row(0, 0.5);
        assert!(
            (mid[0] - 8.0 / 17.0).abs() < 1e-6 && (mid[1] - 15.0 / 17.0).abs() < 1e-6,
            "{mid:?}"
        );
        assert_eq!(c.counts[5], 9); // ψ ∈ {0.46..0.54}: 9 states of group 0
        assert_eq!(c.empty_cells(), 0);
        assert_eq!(c.bin(0.0), 0);
        assert_eq!(c.bin(1.0), 10);
        assert_eq!(c.bin(0.26), 3);
    }
}
