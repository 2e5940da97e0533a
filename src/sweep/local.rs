//! The local executor: a sweep's unfinished runs as `contrairl-gpu train` child processes,
//! `jobs` at a time with `threads` each, finished runs skipped, started ones resumed, a
//! progress view of the whole grid (bars on a terminal, one line per event otherwise).
//! Each child holds its run's lock ([`crate::irl::run::lock`]), so a run another process is
//! training is left alone, and an interrupted sweep — Ctrl-C stops the children with it —
//! picks every run up from its last checkpoint the next time.

use std::collections::VecDeque;
use std::io::IsTerminal;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use indicatif::{MultiProgress, ProgressBar, ProgressStyle};

use super::grid::PlannedRun;
use super::plan::{run_state, RunState, Sweep};

/// How many runs at a time, and threads per run, as asked (`None`: the default of
/// [`LocalOptions::layout`]), on `cores` cores.
#[derive(Clone, Copy, Debug)]
pub struct LocalOptions {
    pub jobs: Option<usize>,
    pub threads: Option<usize>,
    pub cores: usize,
}

impl LocalOptions {
    /// Runs at a time and threads each for `queued` runs: every core busy, as many runs at
    /// once as there are cores (or cores / threads), fewer when fewer are queued, their
    /// threads then sharing the cores.
    pub fn layout(&self, queued: usize) -> (usize, usize) {
        let jobs = self.jobs.unwrap_or_else(|| {
            let per_core = self.cores / self.threads.unwrap_or(1);
            per_core.min(queued).max(1)
        });
        let threads = self.threads.unwrap_or((self.cores / jobs).max(1));
        (jobs, threads)
    }
}

/// What a local sweep did.
#[derive(Debug, Default)]
pub struct Outcome {
    /// Runs that were done before it started.
    pub already_done: Vec<String>,
    /// Runs it brought to their last epoch.
    pub finished: Vec<String>,
    /// Runs another process held; left alone.
    pub busy: Vec<String>,
    /// `(run, why)` of the runs whose `train` failed.
    pub failed: Vec<(String, String)>,
}

struct Active {
    run: PlannedRun,
    child: Child,
    bar: ProgressBar,
    started: Instant,
}

/// Runs every unfinished run of `runs` (planned in `sweep`) to its last epoch.
pub fn run_local(
    sweep: &Sweep,
    runs: &[PlannedRun],
    opts: LocalOptions,
) -> anyhow::Result<Outcome> {
    let exe = std::env::current_exe()
        .map_err(|e| anyhow::anyhow!("cannot find this program's own path to start runs: {e}"))?;
    let mut out = Outcome::default();
    let mut queue = VecDeque::new();
    for r in runs {
        match run_state(&sweep.run_dir(&r.name), r.config.run.epochs)? {
            RunState::Done { .. } => out.already_done.push(r.name.clone()),
            RunState::Running { .. } => out.busy.push(r.name.clone()),
            _ => queue.push_back(r.clone()),
        }
    }
    let (jobs, threads) = opts.layout(queue.len());
    let ui = Ui::new(runs.len() as u64);
    ui.total.set_position(out.already_done.len() as u64);
    ui.say(&format!(
        "sweep {}: {} runs — {} done already, {} to run, {} busy in another process; {} at a time, {} threads each",
        sweep.dir.display(),
        runs.len(),
        out.already_done.len(),
        queue.len(),
        out.busy.len(),
        jobs,
        threads
    ));
    for b in &out.busy {
        ui.say(&format!("  {b}: in use by another process, left alone"));
    }
    let mut active: Vec<Active> = Vec::new();
    while !queue.is_empty() || !active.is_empty() {
        while active.len() < jobs {
            let Some(run) = queue.pop_front() else { break };
            // another process may have taken or finished it since the sweep began
            match run_state(&sweep.run_dir(&run.name), run.config.run.epochs)? {
                RunState::Done { .. } => {
                    ui.total.inc(1);
                    ui.say(&format!("  {}: done by another process", run.name));
                    out.already_done.push(run.name.clone());
                    continue;
                }
                RunState::Running { .. } => {
                    ui.say(&format!(
                        "  {}: in use by another process, left alone",
                        run.name
                    ));
                    out.busy.push(run.name.clone());
                    continue;
                }
                _ => {}
            }
            match start(sweep, &exe, &run, threads, &ui) {
                Ok(a) => active.push(a),
                Err(e) => {
                    let why = format!("{e:#}");
                    ui.say(&format!("  {}: could not start: {why}", run.name));
                    sweep.record_failure(&run.name, &why)?;
                    out.failed.push((run.name.clone(), why));
                }
            }
        }
        std::thread::sleep(Duration::from_millis(250));
        let mut i = 0;
        while i < active.len() {
            let a = &mut active[i];
            let epochs = a.run.config.run.epochs;
            if let Ok(s) = run_state(&sweep.run_dir(&a.run.name), epochs) {
                a.bar.set_position(s.epochs_done() as u64);
            }
            match a.child.try_wait()? {
                None => i += 1,
                Some(status) => {
                    let a = active.swap_remove(i);
                    a.bar.finish_and_clear();
                    let name = a.run.name.clone();
                    let state = run_state(&sweep.run_dir(&name), epochs)?;
                    let secs = a.started.elapsed().as_secs_f64();
                    if status.success() && state.is_done() {
                        ui.total.inc(1);
                        ui.say(&format!("  {name}: done ({secs:.0} s)"));
                        out.finished.push(name);
                    } else {
                        let why = format!(
                            "`train` exited with {status} at epoch {}/{epochs} after {secs:.0} s; its output: {}{}",
                            state.epochs_done(),
                            sweep.log_path(&name).display(),
                            last_lines(&sweep.log_path(&name), 3)
                        );
                        ui.say(&format!("  {name}: FAILED: {why}"));
                        sweep.record_failure(&name, &why)?;
                        out.failed.push((name, why));
                    }
                }
            }
        }
    }
    ui.total.finish_and_clear();
    Ok(out)
}

fn start(
    sweep: &Sweep,
    exe: &std::path::Path,
    run: &PlannedRun,
    threads: usize,
    ui: &Ui,
) -> anyhow::Result<Active> {
    let dir = sweep.run_dir(&run.name);
    let started = dir.join("run.toml").exists();
    let args = sweep.train_args(run, threads, started);
    let log_path = sweep.log_path(&run.name);
    let mut log = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&log_path)
        .map_err(|e| anyhow::anyhow!("cannot open {}: {e}", log_path.display()))?;
    use std::io::Write;
    writeln!(log, "== sweep: {} {}", exe.display(), args.join(" "))?;
    sweep.clear_failure(&run.name);
    let child = Command::new(exe)
        .args(&args)
        .stdin(Stdio::null())
        .stdout(Stdio::from(log.try_clone()?))
        .stderr(Stdio::from(log))
        .spawn()
        .map_err(|e| anyhow::anyhow!("cannot start {}: {e}", exe.display()))?;
    let bar = ui.run_bar(&run.name, run.config.run.epochs as u64);
    ui.say(&format!(
        "  {}: {}",
        run.name,
        if started { "resumed" } else { "started" }
    ));
    Ok(Active {
        run: run.clone(),
        child,
        bar,
        started: Instant::now(),
    })
}

/// The last `n` non-empty lines of a log, as `; last lines: …` (empty when none).
fn last_lines(path: &std::path::Path, n: usize) -> String {
    let Ok(text) = std::fs::read_to_string(path) else {
        return String::new();
    };
    let lines: Vec<&str> = text.lines().filter(|l| !l.trim().is_empty()).collect();
    let tail = &lines[lines.len().saturating_sub(n)..];
    if tail.is_empty() {
        String::new()
    } else {
        format!("; last lines: {}", tail.join(" | "))
    }
}

/// Bars on a terminal (stderr), plain lines otherwise.
struct Ui {
    multi: MultiProgress,
    total: ProgressBar,
    terminal: bool,
}

impl Ui {
    fn new(runs: u64) -> Self {
        let terminal = std::io::stderr().is_terminal();
        let multi = MultiProgress::new();
        let total = multi.add(ProgressBar::new(runs));
        total.set_style(
            ProgressStyle::with_template("sweep [{bar:30}] {pos}/{len} runs done ({elapsed})")
                .expect("valid template")
                .progress_chars("=> "),
        );
        if !terminal {
            total.set_draw_target(indicatif::ProgressDrawTarget::hidden());
        }
        Self {
            multi,
            total,
            terminal,
        }
    }

    fn run_bar(&self, name: &str, epochs: u64) -> ProgressBar {
        let bar = self.multi.add(ProgressBar::new(epochs));
        bar.set_style(
            ProgressStyle::with_template("  {prefix} [{bar:20}] epoch {pos}/{len} ({elapsed})")
                .expect("valid template")
                .progress_chars("=> "),
        );
        bar.set_prefix(name.to_string());
        if !self.terminal {
            bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
        }
        bar
    }

    fn say(&self, line: &str) {
        if self.terminal {
            let _ = self.multi.println(line);
        } else {
            println!("{line}");
        }
    }
}
