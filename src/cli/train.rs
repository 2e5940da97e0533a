//! `contrairl-gpu train`: a reward-learning method (ConTraIRL by default, Algorithm 1) end to
//! end on one env's contexts, writing a resumable run directory (see [`crate::irl::run`]).

use std::path::PathBuf;

use anyhow::Result;

use crate::engine::{select, Backend, DeviceRequest, SelectedBackend};
use crate::envs::EnvKind;
use crate::irl::config::{RewardKind, TrainConfig};
use crate::irl::method::Method;
use crate::irl::run::{read_run, resume, train_new, train_oracle, Progress, RunSpec};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Reward-learning method (default contrairl). With --resume: checked against the run's.
    #[arg(long, value_enum)]
    pub method: Option<Method>,
    /// Environment (swimmer, halfcheetah, walker2d, ant).
    #[arg(long, default_value = "swimmer")]
    pub env: String,
    /// Expert demo directory (`<dynamics>/<goal>.npz` per context); default `assets/demos/<env>`.
    #[arg(long)]
    pub demos: Option<PathBuf>,
    /// Preset: `quick` (CPU-sized) or `paper`. Default: `paper` on a hardware GPU, else `quick`.
    #[arg(long)]
    pub preset: Option<String>,
    /// TOML file overriding keys of the preset (see assets/presets/*.toml for every key).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Compute device: auto, gpu, software, cpu.
    #[arg(long, default_value = "auto")]
    pub device: String,
    /// Overrides `run.seed`.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Overrides `run.epochs` (with --resume: extends the run).
    #[arg(long)]
    pub epochs: Option<usize>,
    /// Overrides `run.target_fraction` (0.2, 0.1, 0.05).
    #[arg(long)]
    pub target_fraction: Option<f64>,
    /// Edited context table (default: the built-in one of the env).
    #[arg(long)]
    pub contexts: Option<PathBuf>,
    /// Run directory; default `runs/<env>-<preset>-seed<S>` (`runs/<env>-<method>-<preset>-seed<S>`
    /// for C-AIRL and TraIRL).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Worker threads of the CPU backend and the envs; overrides `run.threads` (0 = all
    /// cores). Results on the CPU backend do not depend on it (docs/reproducibility.md).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Train the oracle of this protocol instead — SAC on the ground-truth reward with the
    /// same env, contexts, epochs, seed, evaluation and SAC settings — into the oracle cache,
    /// where every run of that protocol finds it for its oracle-normalised scores.
    #[arg(long, conflicts_with = "out")]
    pub oracle: bool,
    /// The oracle cache directory (default `runs/oracle`).
    #[arg(long)]
    pub oracle_cache: Option<PathBuf>,
    /// Continue the interrupted run in this directory (its config and demos are reused).
    #[arg(long, conflicts_with_all = ["env", "demos", "preset", "config", "seed", "target_fraction", "contexts", "out", "oracle", "oracle_cache"])]
    pub resume: Option<PathBuf>,
}

/// Progress bars: one per epoch over its env steps, then the epoch's report line with an
/// estimate of the time the rest of the run takes.
#[derive(Default)]
struct Bars {
    bar: Option<indicatif::ProgressBar>,
    eta: RunEta,
}

/// The rest of a run's time from the epochs this process has finished: their mean wall time
/// times the epochs left (epoch 1 also holds SAC's warm-up, so early estimates run high).
#[derive(Default)]
struct RunEta {
    /// Wall seconds of each epoch finished by this process.
    epoch_seconds: Vec<f64>,
    started: Option<std::time::Instant>,
    epoch: usize,
    epochs: usize,
}

impl RunEta {
    fn start(&mut self, epoch: usize, epochs: usize) {
        self.started = Some(std::time::Instant::now());
        (self.epoch, self.epochs) = (epoch, epochs);
    }

    fn finish(&mut self) {
        if let Some(t) = self.started.take() {
            self.epoch_seconds.push(t.elapsed().as_secs_f64());
        }
    }

    /// Seconds left after the epochs finished so far, from their mean; `None` before the first.
    fn seconds_left(&self, done: usize) -> Option<f64> {
        let n = self.epoch_seconds.len();
        (n > 0).then(|| {
            let mean = self.epoch_seconds.iter().sum::<f64>() / n as f64;
            mean * self.epochs.saturating_sub(done) as f64
        })
    }
}

/// `s` seconds as `1 h 05 min`, `12 min` or `40 s`.
fn duration_words(s: f64) -> String {
    let s = s.round() as u64;
    match s {
        0..=89 => format!("{s} s"),
        90..=3599 => format!("{} min", (s + 30) / 60),
        _ => format!("{} h {:02} min", s / 3600, (s % 3600 + 30) / 60),
    }
}

impl Progress for Bars {
    fn epoch_start(&mut self, epoch: usize, epochs: usize, steps: usize) {
        self.eta.start(epoch, epochs);
        let bar = indicatif::ProgressBar::new(steps as u64);
        bar.set_style(
            indicatif::ProgressStyle::with_template(
                "{prefix} [{bar:30}] {pos}/{len} env steps per context ({per_sec}, eta {eta})",
            )
            .expect("valid template")
            .progress_chars("=> "),
        );
        let left = match self.eta.seconds_left(epoch - 1) {
            Some(s) => format!(", run ≈ {} left", duration_words(s)),
            None => String::new(),
        };
        bar.set_prefix(format!("epoch {epoch}/{epochs}{left}"));
        self.bar = Some(bar);
    }
    fn policy_step(&mut self) {
        if let Some(b) = &self.bar {
            b.inc(1);
        }
    }
    fn epoch_end(&mut self, line: &str) {
        if let Some(b) = self.bar.take() {
            b.finish_and_clear();
        }
        self.eta.finish();
        match self.eta.seconds_left(self.eta.epoch) {
            Some(s) if self.eta.epoch < self.eta.epochs => {
                println!("{line}; about {} left", duration_words(s))
            }
            _ => println!("{line}"),
        }
    }
}

pub fn run(args: &Args) -> Result<()> {
    let backend = select(args.device.parse::<DeviceRequest>()?)?;
    let hardware_gpu = matches!(backend, SelectedBackend::Gpu(_)) && args.device != "software";
    // everything is read and validated before anything is written
    let job = if let Some(dir) = &args.resume {
        let (spec, config) = read_run(dir)?;
        if let Some(m) = args.method {
            anyhow::ensure!(
                m == spec.method,
                "{} is a {} run; it cannot be resumed with --method {m}",
                dir.display(),
                spec.method
            );
        }
        Job::Resume {
            dir: dir.clone(),
            threads: args.threads.unwrap_or(config.run.threads),
        }
    } else {
        new_job(args, hardware_gpu)?
    };
    let threads = match &job {
        Job::Resume { threads, .. } => *threads,
        Job::New { config, .. } => config.run.threads,
    };
    match backend {
        SelectedBackend::Cpu(b) => rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()?
            .install(|| {
                // inside the run's pool, so the line names the threads the run uses
                println!("device: {}", b.name());
                run_job(&b, args, job)
            }),
        SelectedBackend::Gpu(b) => {
            println!("device: {}", b.name());
            run_job(b.as_ref(), args, job)
        }
    }
}

/// What `train` was asked to do, resolved and validated.
enum Job {
    New {
        dir: PathBuf,
        spec: RunSpec,
        config: Box<TrainConfig>,
    },
    Resume {
        dir: PathBuf,
        threads: usize,
    },
}

fn new_job(args: &Args, hardware_gpu: bool) -> Result<Job> {
    let kind: EnvKind = args.env.parse()?;
    let preset = args
        .preset
        .clone()
        .unwrap_or_else(|| if hardware_gpu { "paper" } else { "quick" }.to_string());
    let mut config = match &args.config {
        Some(p) => {
            let text = std::fs::read_to_string(p)
                .map_err(|e| anyhow::anyhow!("cannot read config {}: {e}", p.display()))?;
            TrainConfig::from_file_over(&text, &p.display().to_string(), &preset)?
        }
        None => TrainConfig::preset(&preset)?,
    };
    if let Some(s) = args.seed {
        config.run.seed = s;
    }
    if let Some(e) = args.epochs {
        config.run.epochs = e;
    }
    if let Some(f) = args.target_fraction {
        config.run.target_fraction = f;
    }
    if let Some(t) = args.threads {
        config.run.threads = t;
    }
    let method = args.method.unwrap_or_default();
    crate::irl::registry::add_method_section(&mut config, method);
    config.validate()?;
    let own_policy = method == Method::Sfm
        && config
            .sfm
            .as_ref()
            .is_some_and(|s| s.actor == crate::irl::methods::sfm::SfmActor::Td3);
    if kind.terminates()
        && !own_policy
        && !args.oracle
        && config.run.reward == RewardKind::Learned
        && config.run.reward_shift == 0.0
    {
        tracing::warn!(
            "{kind} ends an episode on a fall (an unhealthy state), and the learned reward SAC trains on is unshifted (run.reward_shift = 0, the paper's): where it is negative a learner earns more by falling early. run.reward_shift = 1 (experiments/termination/reward-shift.toml) prices a fall at the reward's floor (docs/training.md, Termination)"
        );
    }
    let env_name = kind.to_string();
    let spec = RunSpec {
        method,
        env: env_name.clone(),
        demos: args
            .demos
            .clone()
            .unwrap_or_else(|| PathBuf::from(format!("assets/demos/{env_name}"))),
        contexts: args.contexts.clone(),
        oracle_cache: args.oracle_cache.clone(),
        demos_sha256: None,
    };
    // ConTraIRL's runs keep their names; another method's name says which
    let tag = match method {
        Method::Contrairl => String::new(),
        m => format!("-{m}"),
    };
    let dir = args.out.clone().unwrap_or_else(|| {
        PathBuf::from(format!(
            "runs/{env_name}{tag}-{}-seed{}",
            config.run.preset, config.run.seed
        ))
    });
    Ok(Job::New {
        dir,
        spec,
        config: Box::new(config),
    })
}

fn run_job<B: Backend>(b: &B, args: &Args, job: Job) -> Result<()> {
    let mut bars = Bars::default();
    let summary = match job {
        Job::Resume { dir, .. } => {
            println!("resuming {}", dir.display());
            resume(b, &dir, args.epochs, &mut bars)?
        }
        Job::New { spec, config, .. } if args.oracle => {
            println!(
                "training the oracle (SAC on the ground-truth reward) of {} (preset {}, {} epochs, seed {})",
                spec.env, config.run.preset, config.run.epochs, config.run.seed
            );
            let (oracle, dir) = train_oracle(b, &spec, &config, &mut bars)?;
            let mut s = format!(
                "oracle in {} (last {} epochs' mean ground-truth return):\n",
                dir.display(),
                oracle.score_epochs
            );
            for (c, r) in &oracle.returns {
                s.push_str(&format!("  {c}: {r:.1}\n"));
            }
            s
        }
        Job::New { dir, spec, config } => {
            println!(
                "training {} on {} (preset {}, {} epochs, {} threads) into {}",
                spec.method.title(),
                spec.env,
                config.run.preset,
                config.run.epochs,
                rayon::current_num_threads(),
                dir.display()
            );
            train_new(b, &dir, &spec, &config, &mut bars)?
        }
    };
    println!("\n{summary}");
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_run_estimate_is_the_mean_epoch_times_the_epochs_left() {
        let mut eta = RunEta {
            epoch_seconds: vec![10.0, 30.0],
            epochs: 5,
            ..RunEta::default()
        };
        assert_eq!(eta.seconds_left(2), Some(60.0));
        assert_eq!(eta.seconds_left(5), Some(0.0));
        eta.epoch_seconds.clear();
        assert_eq!(eta.seconds_left(0), None);
        assert_eq!(duration_words(40.4), "40 s");
        assert_eq!(duration_words(725.0), "12 min");
        assert_eq!(duration_words(3900.0), "1 h 05 min");
    }
}
