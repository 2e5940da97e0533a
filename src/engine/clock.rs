//! Both clocks a timing needs: the wall clock and the process's CPU time (all its threads),
//! so that a slow figure says whether the program was slow or the machine was busy.
//!
//! The CPU share of a span is `cpu / (wall × threads)`: ≈ 1 when every thread of the run had
//! a core the whole time, well below it when other work on the machine took the cores (or the
//! program left its threads idle).

use std::time::{Duration, Instant};

/// Below this CPU share a timing is flagged: the run got less than ≈ 80% of its threads.
pub const BUSY_SHARE: f64 = 0.8;

/// The process's CPU time so far, every thread's user and system time summed
/// (`CLOCK_PROCESS_CPUTIME_ID`).
pub fn process_cpu_time() -> Duration {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; the clock id is a constant of the platform.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_PROCESS_CPUTIME_ID, &mut ts) };
    assert_eq!(rc, 0, "clock_gettime(CLOCK_PROCESS_CPUTIME_ID) failed");
    Duration::new(ts.tv_sec as u64, ts.tv_nsec as u32)
}

/// A moment on both clocks.
#[derive(Clone, Copy, Debug)]
pub struct Stamp {
    wall: Instant,
    cpu: Duration,
}

impl Stamp {
    pub fn now() -> Self {
        Stamp {
            wall: Instant::now(),
            cpu: process_cpu_time(),
        }
    }

    /// Wall and CPU seconds since this stamp.
    pub fn elapsed(&self) -> Spent {
        Spent {
            wall: self.wall.elapsed().as_secs_f64(),
            cpu: process_cpu_time().saturating_sub(self.cpu).as_secs_f64(),
        }
    }
}

/// Seconds of one span on both clocks.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Spent {
    pub wall: f64,
    pub cpu: f64,
}

impl Spent {
    /// `cpu / (wall × threads)` (`None` for an empty span).
    pub fn share(&self, threads: usize) -> Option<f64> {
        let avail = self.wall * threads.max(1) as f64;
        (avail > 0.0).then(|| self.cpu / avail)
    }
}

impl std::ops::AddAssign for Spent {
    fn add_assign(&mut self, o: Spent) {
        self.wall += o.wall;
        self.cpu += o.cpu;
    }
}

/// A CPU share in words for logs and reports, e.g. `CPU 97% of 2 threads`, with a warning
/// below [`BUSY_SHARE`].
pub fn share_words(share: f64, threads: usize) -> String {
    let mut s = format!(
        "CPU {:.0}% of {threads} thread{}",
        100.0 * share,
        if threads == 1 { "" } else { "s" }
    );
    if share < BUSY_SHARE {
        s += " — below 80%: the machine was busy (or the run oversubscribed), so its times read slow";
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_busy_thread_counts_its_cpu_time() {
        // spin until 20 ms of CPU have passed (at most 5 s of wall time on a busy machine);
        // other tests of the process may add theirs, so only the lower bound is checked
        let start = Stamp::now();
        let mut x = 0u64;
        while start.elapsed().cpu < 0.02 && start.elapsed().wall < 5.0 {
            x = x.wrapping_mul(6364136223846793005).wrapping_add(1);
        }
        std::hint::black_box(x);
        let s = start.elapsed();
        assert!(s.cpu >= 0.02 && s.wall > 0.0, "{s:?}");
    }

    #[test]
    fn the_share_is_cpu_over_wall_times_threads() {
        let s = Spent {
            wall: 2.0,
            cpu: 3.0,
        };
        assert_eq!(s.share(2), Some(0.75));
        assert_eq!(s.share(1), Some(1.5));
        let mut t = s;
        t += Spent {
            wall: 2.0,
            cpu: 1.0,
        };
        assert_eq!(t.share(2), Some(0.5));
    }

    #[test]
    fn share_words_flag_a_busy_machine() {
        assert_eq!(share_words(0.97, 2), "CPU 97% of 2 threads");
        assert!(share_words(0.55, 1).starts_with("CPU 55% of 1 thread — below 80%"));
        assert_eq!(Spent::default().share(2), None);
    }
}
