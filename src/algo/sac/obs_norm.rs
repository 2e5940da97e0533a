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
}
