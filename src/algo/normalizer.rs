//! Running mean / variance of observations (Welford's parallel merge), used to normalise
//! states for ARS, SAC and the encoders.

/// Running statistics of vectors of a fixed dimension.
#[derive(Clone, Debug, PartialEq)]
pub struct RunningStats {
    pub count: f64,
    pub mean: Vec<f64>,
    /// Sum of squared deviations from the mean (M2), per dimension.
    pub m2: Vec<f64>,
}

impl RunningStats {
    pub fn new(dim: usize) -> Self {
        RunningStats {
            count: 0.0,
            mean: vec![0.0; dim],
            m2: vec![0.0; dim],
        }
    }

    pub fn dim(&self) -> usize {
        self.mean.len()
    }

    /// Adds one sample.
    pub fn push(&mut self, x: &[f64]) {
        self.count += 1.0;
        for ((m, m2), &v) in self.mean.iter_mut().zip(&mut self.m2).zip(x) {
            let d = v - *m;
            *m += d / self.count;
            *m2 += d * (v - *m);
        }
    }

    /// Merges another set of statistics (Chan et al.'s parallel update).
    pub fn merge(&mut self, other: &RunningStats) {
        if other.count == 0.0 {
            return;
        }
        let n = self.count + other.count;
        for i in 0..self.dim() {
            let d = other.mean[i] - self.mean[i];
            self.mean[i] += d * other.count / n;
            self.m2[i] += other.m2[i] + d * d * self.count * other.count / n;
        }
        self.count = n;
    }

    /// Standard deviation per dimension, floored at `min_std` (constant dims stay finite).
    pub fn std(&self, min_std: f64) -> Vec<f64> {
        self.m2
            .iter()
            .map(|m2| {
                if self.count > 1.0 {
                    (m2 / self.count).sqrt().max(min_std)
                } else {
                    1.0
                }
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn merge_equals_sequential() {
        let xs: Vec<[f64; 2]> = (0..50)
            .map(|i| [i as f64 * 0.3, (i as f64).sin()])
            .collect();
        let mut all = RunningStats::new(2);
        xs.iter().for_each(|x| all.push(x));
        let (mut a, mut b) = (RunningStats::new(2), RunningStats::new(2));
        xs[..17].iter().for_each(|x| a.push(x));
        xs[17..].iter().for_each(|x| b.push(x));
        a.merge(&b);
        for i in 0..2 {
            assert!((a.mean[i] - all.mean[i]).abs() < 1e-12);
            assert!((a.m2[i] - all.m2[i]).abs() < 1e-9);
        }
        let mean0 = xs.iter().map(|x| x[0]).sum::<f64>() / 50.0;
        assert!((all.mean[0] - mean0).abs() < 1e-12);
    }
}
