//! `contrairl-gpu train`: ConTraIRL end to end (Algorithm 1) on one env's contexts, writing a
//! resumable run directory (see [`crate::irl::run`]).

use std::path::PathBuf;

use anyhow::Result;

use crate::engine::{select, Backend, DeviceRequest, SelectedBackend};
use crate::envs::EnvKind;
use crate::irl::config::TrainConfig;
use crate::irl::run::{resume, train_new, Progress, RunSpec};

#[derive(clap::Args, Debug)]
pub struct Args {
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
    /// Run directory; default `runs/<env>-<preset>-seed<S>`.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Continue the interrupted run in this directory (its config and demos are reused).
    #[arg(long, conflicts_with_all = ["env", "demos", "preset", "config", "seed", "target_fraction", "contexts", "out"])]
    pub resume: Option<PathBuf>,
}

/// Progress bars: one per epoch over its env steps, then the epoch's report line.
struct Bars {
    bar: Option<indicatif::ProgressBar>,
}

impl Progress for Bars {
    fn epoch_start(&mut self, epoch: usize, epochs: usize, steps: usize) {
        let bar = indicatif::ProgressBar::new(steps as u64);
        bar.set_style(
            indicatif::ProgressStyle::with_template(
                "{prefix} [{bar:30}] {pos}/{len} env steps per context ({per_sec}, eta {eta})",
            )
            .expect("valid template")
            .progress_chars("=> "),
        );
        bar.set_prefix(format!("epoch {epoch}/{epochs}"));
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
        println!("{line}");
    }
}

pub fn run(args: &Args) -> Result<()> {
    let backend = select(args.device.parse::<DeviceRequest>()?)?;
    println!("device: {}", backend.describe());
    match backend {
        SelectedBackend::Cpu(b) => rayon::ThreadPoolBuilder::new()
            .build()?
            .install(|| run_on(&b, args, false)),
        SelectedBackend::Gpu(b) => {
            let hardware = args.device != "software";
            run_on(b.as_ref(), args, hardware)
        }
    }
}

fn run_on<B: Backend>(b: &B, args: &Args, hardware_gpu: bool) -> Result<()> {
    let mut bars = Bars { bar: None };
    let summary = if let Some(dir) = &args.resume {
        println!("resuming {}", dir.display());
        resume(b, dir, args.epochs, &mut bars)?
    } else {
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
        config.validate()?;
        let env_name = kind.to_string();
        let spec = RunSpec {
            env: env_name.clone(),
            demos: args
                .demos
                .clone()
                .unwrap_or_else(|| PathBuf::from(format!("assets/demos/{env_name}"))),
            contexts: args.contexts.clone(),
        };
        let out = args.out.clone().unwrap_or_else(|| {
            PathBuf::from(format!(
                "runs/{env_name}-{}-seed{}",
                config.run.preset, config.run.seed
            ))
        });
        println!(
            "training ConTraIRL on {} (preset {}, {} epochs) into {}",
            kind.gym_id(),
            config.run.preset,
            config.run.epochs,
            out.display()
        );
        train_new(b, &out, &spec, &config, &mut bars)?
    };
    println!("\n{summary}");
    Ok(())
}
