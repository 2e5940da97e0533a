//! Time by phase of the training loop (acting, env stepping, replay, relabelling, SAC
//! updates, reward learning, evaluation, checkpoints), on the wall clock and the process's
//! CPU clock: the profile `train` writes per epoch to `timings.csv`. On the GPU backend a
//! phase also holds the wait for work queued before it.

use crate::engine::clock::{Spent, Stamp};

/// Wall and CPU seconds per named phase, in the order the phases first ran.
#[derive(Clone, Debug, Default)]
pub struct PhaseTimes {
    spent: Vec<(&'static str, Spent)>,
}

impl PhaseTimes {
    /// Adds the time since `start` to `phase`.
    pub fn add(&mut self, phase: &'static str, start: Stamp) {
        self.add_spent(phase, start.elapsed());
    }

    pub fn add_spent(&mut self, phase: &'static str, spent: Spent) {
        match self.spent.iter_mut().find(|(p, _)| *p == phase) {
            Some((_, s)) => *s += spent,
            None => self.spent.push((phase, spent)),
        }
    }

    /// Runs `f`, adding its time to `phase`.
    pub fn time<T>(&mut self, phase: &'static str, f: impl FnOnce() -> T) -> T {
        let start = Stamp::now();
        let out = f();
        self.add(phase, start);
        out
    }

    /// Adds every phase of `other`.
    pub fn merge(&mut self, other: PhaseTimes) {
        for (p, s) in other.spent {
            self.add_spent(p, s);
        }
    }

    /// The phases and their times, leaving this empty.
    pub fn take(&mut self) -> Vec<(&'static str, Spent)> {
        std::mem::take(&mut self.spent)
    }

    pub fn total(&self) -> Spent {
        let mut t = Spent::default();
        for (_, s) in &self.spent {
            t += *s;
        }
        t
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spent(wall: f64, cpu: f64) -> Spent {
        Spent { wall, cpu }
    }

    #[test]
    fn phases_accumulate_in_first_run_order() {
        let mut t = PhaseTimes::default();
        t.add_spent("env", spent(1.0, 2.0));
        t.add_spent("update", spent(2.0, 3.5));
        t.add_spent("env", spent(0.5, 1.0));
        let mut u = PhaseTimes::default();
        u.add_spent("eval", spent(0.25, 0.25));
        u.add_spent("update", spent(1.0, 0.5));
        t.merge(u);
        assert_eq!(t.total(), spent(4.75, 7.25));
        assert_eq!(
            t.take(),
            vec![
                ("env", spent(1.5, 3.0)),
                ("update", spent(3.0, 4.0)),
                ("eval", spent(0.25, 0.25))
            ]
        );
        assert!(t.take().is_empty());
    }
}
