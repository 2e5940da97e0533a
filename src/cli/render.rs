//! `contrairl-gpu render`: one episode of a policy checkpoint in a context, rendered headless
//! by MuJoCo's own renderer (EGL on Mesa) to a GIF or an MP4; with `--run`, the run's learned
//! reward of every step drawn as a strip under the frames. A CSV beside the video holds what
//! the frames and the strip show, step by step.

use std::fmt::Write as _;
use std::path::PathBuf;

use anyhow::{bail, Result};

use crate::engine::CpuBackend;
use crate::envs::{phase_of_step, ContextTable, Env, EnvKind};
use crate::mujoco::render::{CameraSpec, Renderer};
use crate::mujoco::Data;
use crate::report::video::{compose, Strip, VideoWriter, STRIP_H};

use super::PolicyInContext;

#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(flatten)]
    pub target: PolicyInContext,
    /// Video file: `.gif`, or `.mp4` (needs ffmpeg). `<out>.csv` gets the per-step values.
    #[arg(long)]
    pub out: PathBuf,
    /// A run directory: its learned reward of each step is drawn under the frames.
    #[arg(long)]
    pub run: Option<PathBuf>,
    /// Steps to render at most (the episode may end sooner).
    #[arg(long, default_value_t = 1000)]
    pub steps: usize,
    /// Render every k-th step (the strip and the CSV keep every step).
    #[arg(long, default_value_t = 1)]
    pub every: usize,
    #[arg(long, default_value_t = 480)]
    pub width: usize,
    #[arg(long, default_value_t = 320)]
    pub height: usize,
    /// Reset seed of the episode.
    #[arg(long, default_value_t = 12345)]
    pub seed: u64,
}

/// A camera that follows the root body, per env (Gymnasium's default distances).
fn camera(kind: EnvKind) -> CameraSpec {
    let (distance, elevation) = match kind {
        EnvKind::HalfCheetah => (4.0, -20.0),
        EnvKind::Walker2d => (4.0, -20.0),
        EnvKind::Ant => (6.0, -30.0),
        EnvKind::Swimmer => (2.5, -45.0),
        EnvKind::InvertedPendulum => (3.0, -10.0),
    };
    CameraSpec {
        track_body: 1,
        distance,
        elevation,
        azimuth: 90.0,
    }
}

pub fn run(a: &Args) -> Result<()> {
    if a.steps == 0 || a.every == 0 {
        bail!("--steps and --every must be at least 1");
    }
    VideoWriter::check_format(&a.out)?;
    let (kind, policy, _) = crate::algo::expert::load_policy(&a.target.policy)?;
    let b = CpuBackend::new();
    let mut reward = match &a.run {
        Some(dir) => {
            let r = crate::irl::run::load_reward(&b, dir)?;
            anyhow::ensure!(
                r.spec.env == kind.to_string(),
                "{} is a {} run; the policy {} is for {kind}",
                dir.display(),
                r.spec.env,
                a.target.policy.display()
            );
            Some((r, dir))
        }
        None => None,
    };
    let table = match &reward {
        Some((r, _)) => r.table.clone(),
        None => ContextTable::builtin(kind)?,
    };
    let c = table.find(&a.target.context)?.clone();
    let model = Env::load_model(kind)?;
    let mut env = Env::for_context(&table, &c, model, a.seed)?;
    env.reset()?;
    let model = env.data().model().clone();
    let mut renderer = Renderer::new(model.clone(), a.width, a.height, camera(kind))?;
    // the episode first (states, rewards), then the frames: the strip's scale needs it all
    let (mut qpos, mut qvel, mut obs) = (Vec::new(), Vec::new(), Vec::new());
    let mut true_reward = Vec::new();
    let mut action = vec![0f32; kind.action_dim()];
    let mut o = env.obs().to_vec();
    for _ in 0..a.steps {
        policy.act(&o, &mut action);
        let step = env.step(&action)?;
        o = env.obs().to_vec();
        qpos.push(env.data().qpos().to_vec());
        qvel.push(env.data().qvel().to_vec());
        obs.extend(o.iter().map(|&v| v as f32));
        true_reward.push(step.reward);
        if step.terminated || step.truncated {
            break;
        }
    }
    let steps = true_reward.len();
    let phase: Vec<f32> = (1..=steps).map(phase_of_step).collect();
    // with --run: the learned reward of every step, and the strip's label
    let learned: Option<(Vec<f64>, String)> = match reward.as_mut() {
        Some((r, dir)) => Some((
            r.reward(&b, &c.name, &obs, &phase)?
                .into_iter()
                .map(f64::from)
                .collect(),
            format!("learned reward ({}, epoch {})", dir.display(), r.epoch),
        )),
        None => None,
    };
    let (w, h) = renderer.size();
    let strip = learned.as_ref().map(|(values, label)| Strip {
        label: label.clone(),
        values,
    });
    let learned = learned.as_ref().map(|(values, _)| values);
    // the steps that get a frame: every `every`-th, and the last
    let shown = |k: usize| (k + 1).is_multiple_of(a.every) || k + 1 == steps;
    let out_h = h + if strip.is_some() { STRIP_H } else { 0 };
    let fps = 1.0 / (env.dt() * a.every as f64);
    let mut video = VideoWriter::create(&a.out, w, out_h, fps)?;
    let mut data = Data::new(model);
    let mut rgb = vec![0u8; w * h * 3];
    let mut frames = 0;
    for k in (0..steps).filter(|&k| shown(k)) {
        data.set_state(&qpos[k], &qvel[k])?;
        data.forward();
        renderer.render(&data, &mut rgb);
        match &strip {
            Some(s) => video.push(&compose(&rgb, w, h, s, k)?, w, out_h)?,
            None => video.push(&rgb, w, out_h)?,
        }
        frames += 1;
    }
    video.finish()?;
    let csv_path = a.out.with_extension(format!(
        "{}.csv",
        a.out
            .extension()
            .and_then(|e| e.to_str())
            .unwrap_or("video")
    ));
    let mut csv = String::from("step,phase,ground_truth_reward,learned_reward,frame\n");
    let mut frame = 0;
    for k in 0..steps {
        let _ = writeln!(
            csv,
            "{},{},{},{},{}",
            k + 1,
            phase[k],
            true_reward[k],
            learned.map(|l| l[k].to_string()).unwrap_or_default(),
            if shown(k) {
                frame.to_string()
            } else {
                String::new()
            }
        );
        frame += shown(k) as usize;
    }
    crate::data::write_atomic(&csv_path, csv.as_bytes())?;
    let ret: f64 = true_reward.iter().sum();
    println!(
        "{} in {}: {steps} steps, ground-truth return {ret:.1}{}; {frames} frames {w}×{out_h} at {fps:.0} fps → {} (per step: {})",
        a.target.policy.display(),
        c.name,
        learned
            .map(|l| format!(", learned return {:.2}", l.iter().sum::<f64>()))
            .unwrap_or_default(),
        a.out.display(),
        csv_path.display()
    );
    Ok(())
}
