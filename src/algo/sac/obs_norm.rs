//! Observation normalisation with SB3 `VecNormalize` semantics (obs only): running mean and
//! variance from `RunningMeanStd(epsilon=1e-4)` (count starts at 1e-4, mean 0, var 1),
//! `clip((x − μ) / sqrt(σ² + 1e-8), −clip, clip)`.

/// Running statistics of one agent's observations.
#[derive(Clone, Debug, PartialEq)]
pub struct ObsNorm {
    pub mean: Vec<f64>,
    pub var: Vec<f64>,
    pub count: f64,
    pub clip: f64,
    /// When false, `normalize` is the identity (cast to f32).
    pub enabled: bool,
}

impl ObsNorm {
    pub fn new(dim: usize, clip: f64, enabled: bool) -> Self {
        ObsNorm {
            mean: vec![0.0; dim],
            var: vec![1.0; dim],
            count: 1e-4,
            clip,
            enabled,
        }
    }

    /// Adds one observation (SB3's batch update with a batch of one).
    pub fn update(&mut self, x: &[f64]) {
        if !self.enabled {
            return;
        }
        let tot = self.count + 1.0;
        for ((m, v), &xi) in self.mean.iter_mut().zip(&mut self.var).zip(x) {
            let delta = xi - *m;
            let m2 = *v * self.count + delta * delta * self.count / tot;
            *m += delta / tot;
            *v = m2 / tot;
        }
        self.count = tot;
    }

    /// Normalised copy of `x` as f32.
    pub fn normalize(&self, x: &[f64]) -> Vec<f32> {
        let mut out = vec![0.0; x.len()];
        self.normalize_into(x.iter().copied(), &mut out);
        out
    }

    /// `sqrt(σ² + 1e−8)` per dimension: the denominators of [`ObsNorm::normalize_into`],
    /// computed once for the many rows of [`ObsNorm::normalize_rows`].
    pub fn std(&self) -> Vec<f64> {
        self.var.iter().map(|v| (v + 1e-8).sqrt()).collect()
    }

    /// Normalises the rows `x: (rows, dim)` into `out` with the denominators `std` of
    /// [`ObsNorm::std`]: row by row the values of [`ObsNorm::normalize_into`] (the same f64
    /// operations, the square roots taken once instead of once per row).
    pub fn normalize_rows(&self, std: &[f64], x: &[f32], out: &mut [f32]) {
        if !self.enabled {
            out.copy_from_slice(x);
            return;
        }
        let dim = self.mean.len();
        for (o, xr) in out.chunks_exact_mut(dim).zip(x.chunks_exact(dim)) {
            for (((o, &xi), &m), &sd) in o.iter_mut().zip(xr).zip(&self.mean).zip(std) {
                *o = ((xi as f64 - m) / sd).clamp(-self.clip, self.clip) as f32;
            }
        }
    }

    /// Normalises `x` into `out`.
    pub fn normalize_into(&self, x: impl Iterator<Item = f64>, out: &mut [f32]) {
        for (k, (o, xi)) in out.iter_mut().zip(x).enumerate() {
            *o = if self.enabled {
                ((xi - self.mean[k]) / (self.var[k] + 1e-8).sqrt()).clamp(-self.clip, self.clip)
                    as f32
            } else {
                xi as f32
            };
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_batch_mean_and_variance() {
        let xs = [1.0, 2.0, 4.0, 7.0];
        let mut n = ObsNorm::new(1, 10.0, true);
        xs.iter().for_each(|&x| n.update(&[x]));
        // the 1e-4 prior sample at (0, var 1) barely moves the moments
        assert!((n.mean[0] - 3.5).abs() < 1e-3);
        assert!((n.var[0] - 5.25).abs() < 1e-2);
        let z = n.normalize(&[3.5]);
        assert!(z[0].abs() < 1e-3);
        assert_eq!(n.normalize(&[1e9])[0], 10.0);
    }

    /// Many rows at once give each row's [`ObsNorm::normalize_into`] bits, enabled or not.
    #[test]
    fn rows_at_once_are_the_rows_one_by_one() {
        for enabled in [true, false] {
            let mut n = ObsNorm::new(3, 5.0, enabled);
            for i in 0..50 {
                let t = i as f64;
                n.update(&[t.sin() * 3.0, 0.01 * t, (t * 0.7).cos() - 2.0]);
            }
            let x: Vec<f32> = (0..30).map(|i| (i as f32 * 0.37).sin() * 9.0).collect();
            let mut rows = vec![0.0f32; 30];
            n.normalize_rows(&n.std(), &x, &mut rows);
            for (r, xr) in rows.chunks_exact(3).zip(x.chunks_exact(3)) {
                let mut one = [0.0f32; 3];
                n.normalize_into(xr.iter().map(|&v| v as f64), &mut one);
                assert_eq!(r, one, "enabled {enabled}");
            }
        }
    }
}
