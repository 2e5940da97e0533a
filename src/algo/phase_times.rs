//! Wall time by phase of the training loop (acting, env stepping, replay, relabelling, SAC
//! updates, reward learning, evaluation, checkpoints): the profile `train` writes per epoch
//! to `timings.csv`. On the GPU backend a phase also holds the wait for work queued before it.

use std::time::Instant;

/// Seconds per named phase, in the order the phases first ran.
#[derive(Clone, Debug, Default)]
pub struct PhaseTimes {
    secs: Vec<(&'static str, f64)>,
}

impl PhaseTimes {
    /// Adds the time since `start` to `phase`.
    pub fn add(&mut self, phase: &'static str, start: Instant) {
        self.add_secs(phase, start.elapsed().as_secs_f64());
    }

    pub fn add_secs(&mut self, phase: &'static str, secs: f64) {
        match self.secs.iter_mut().find(|(p, _)| *p == phase) {
            Some((_, s)) => *s += secs,
            None => self.secs.push((phase, secs)),
        }
    }

    /// Runs `f`, adding its wall time to `phase`.
    pub fn time<T>(&mut self, phase: &'static str, f: impl FnOnce() -> T) -> T {
        let start = Instant::now();
        let out = f();
        self.add(phase, start);
        out
    }

    /// Adds every phase of `other`.
    pub fn merge(&mut self, other: PhaseTimes) {
        for (p, s) in other.secs {
            self.add_secs(p, s);
        }
    }

    /// The phases and their seconds, leaving this empty.
    pub fn take(&mut self) -> Vec<(&'static str, f64)> {
        std::mem::take(&mut self.secs)
    }

    pub fn total(&self) -> f64 {
        self.secs.iter().map(|(_, s)| s).sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn phases_accumulate_in_first_run_order() {
        let mut t = PhaseTimes::default();
        t.add_secs("env", 1.0);
        t.add_secs("update", 2.0);
        t.add_secs("env", 0.5);
        let mut u = PhaseTimes::default();
        u.add_secs("eval", 0.25);
        u.add_secs("update", 1.0);
        t.merge(u);
        assert_eq!(t.total(), 4.75);
        assert_eq!(
            t.take(),
            vec![("env", 1.5), ("update", 3.0), ("eval", 0.25)]
        );
        assert!(t.take().is_empty());
    }
}
