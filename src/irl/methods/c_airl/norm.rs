//! A running normaliser of a scalar reward (imitation's `RunningNorm`, AIRL-ME's
//! `RewardFunction`): cumulative mean and variance over every value it was shown, combined
//! batch by batch in f64 (Chan et al.), so the statistics depend only on the batches' order.

/// `(x − mean) / √(var + EPS)` with the statistics of every batch passed to
/// [`RunningNorm::update`].
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RunningNorm {
    pub count: f64,
    pub mean: f64,
    /// Sum of squared deviations from the mean.
    pub m2: f64,
}

/// imitation's `RunningNorm` epsilon.
const EPS: f64 = 1e-5;

impl RunningNorm {
    /// Adds a batch to the statistics.
    pub fn update(&mut self, x: &[f32]) {
        if x.is_empty() {
            return;
        }
        let n = x.len() as f64;
        let mean = x.iter().map(|&v| v as f64).sum::<f64>() / n;
        let m2 = x.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>();
        let total = self.count + n;
        let delta = mean - self.mean;
        self.mean += delta * n / total;
        self.m2 += m2 + delta * delta * self.count * n / total;
        self.count = total;
    }

    /// The variance of everything seen (1 before any data).
    pub fn var(&self) -> f64 {
        if self.count > 0.0 {
            self.m2 / self.count
        } else {
            1.0
        }
    }

    /// Normalises `x` in place (before any data: unchanged).
    pub fn apply(&self, x: &mut [f32]) {
        if self.count == 0.0 {
            return;
        }
        let scale = 1.0 / (self.var() + EPS).sqrt();
        for v in x {
            *v = ((*v as f64 - self.mean) * scale) as f32;
        }
    }

    /// `[count, mean, m2]`, for checkpoints.
    pub fn to_array(&self) -> Vec<f64> {
        vec![self.count, self.mean, self.m2]
    }

    pub fn from_array(a: &[f64]) -> Self {
        RunningNorm {
            count: a[0],
            mean: a[1],
            m2: a[2],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn batches_combine_to_the_statistics_of_all_values() {
        let x: Vec<f32> = (0..50)
            .map(|i| (i as f32 * 0.37).sin() * 3.0 + 1.0)
            .collect();
        let mut one = RunningNorm::default();
        one.update(&x);
        let mut parts = RunningNorm::default();
        for c in x.chunks(7) {
            parts.update(c);
        }
        assert!((one.mean - parts.mean).abs() < 1e-12);
        assert!((one.var() - parts.var()).abs() < 1e-12);
        let mut y = x.clone();
        parts.apply(&mut y);
        let mean = y.iter().map(|&v| v as f64).sum::<f64>() / 50.0;
        let var = y.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / 50.0;
        assert!(
            mean.abs() < 1e-5 && (var - 1.0).abs() < 1e-4,
            "{mean} {var}"
        );
        let mut z = [2.0f32];
        RunningNorm::default().apply(&mut z);
        assert_eq!(z, [2.0], "no data: identity");
    }
}
