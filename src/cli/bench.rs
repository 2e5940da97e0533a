//! `contrairl-gpu bench`: times the engine's hot kernels on each backend side by side.

use std::time::Duration;

use anyhow::Context;

use crate::algo::sac::{Sac, SacConfig};
use crate::engine::bench::{run_bench, time, BenchCase, BenchConfig};
use crate::engine::peak::Peak;
use crate::engine::testing::uniform;
use crate::engine::{
    select, Backend, CpuBackend, DeviceRequest, GpuBackend, SelectedBackend, Transfers,
};

/// Benchmark the compute engine: pairwise loss (N = 4800, d = 4 and 2), encoders, SAC-sized
/// MLPs, whole SAC updates; against the CPU's measured peak.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Backend timed next to the CPU backend: auto (a hardware GPU if present), gpu, software, cpu.
    #[arg(long, default_value = "auto")]
    pub device: String,
    /// Smaller sizes (N = 1000, MLP batch 256) so the software adapter finishes quickly.
    #[arg(long)]
    pub quick: bool,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
    /// Minimum measured time per case, in milliseconds.
    #[arg(long, default_value_t = 500)]
    pub min_time_ms: u64,
    /// Run only these groups of cases: pairwise, encoder, mlp, sac (whole batched SAC
    /// updates; repeatable; default all).
    #[arg(long, value_parser = ["pairwise", "encoder", "mlp", "sac"])]
    pub only: Vec<String>,
}

pub fn run(args: &Args) -> anyhow::Result<()> {
    let cfg = BenchConfig {
        device: args.device.parse::<DeviceRequest>()?,
        quick: args.quick,
        min_time: Duration::from_millis(args.min_time_ms),
        only: args.only.clone(),
    };
    // the device is opened once, for the cases and for the round trips of a SAC update
    let gpu = match cfg.device {
        DeviceRequest::Cpu => None,
        d => match select(d)? {
            SelectedBackend::Gpu(g) => Some(g),
            SelectedBackend::Cpu(_) => None,
        },
    };
    let mut report = run_bench(&cfg, gpu.as_deref()).context("running the engine benchmark")?;
    if args.only.is_empty() || args.only.iter().any(|o| o == "sac") {
        let cases = sac_update_cases(&report.peak, gpu.as_deref(), &cfg)
            .context("timing the SAC updates")?;
        report.cases.extend(cases);
    }
    // host↔device round trips of one SAC update on the device (none on the CPU)
    let transfers = match &gpu {
        Some(g) => Some((g.name(), sac_update_transfers(g.as_ref(), args.quick)?)),
        None => None,
    };
    if args.json {
        let mut value = serde_json::to_value(&report)?;
        if let Some((backend, (what, t))) = &transfers {
            value["transfers_per_sac_update"] =
                serde_json::json!({ "backend": backend, "case": what, "counts": t });
        }
        println!("{}", serde_json::to_string_pretty(&value)?);
    } else {
        print!("{}", report.to_table());
        if let Some((backend, (what, t))) = &transfers {
            println!("\nhost round trips of one SAC update ({what}) on {backend}: {t}");
        }
    }
    Ok(())
}

/// The transfer counters of one SAC update of 12 agents (HalfCheetah sizes; the paper's
/// [256, 256] and batch 1024, or [64, 64] and 256 with `quick`), after a first update.
fn sac_update_transfers<B: Backend>(b: &B, quick: bool) -> anyhow::Result<(String, Transfers)> {
    let (m, o, a) = (12, 17, 6);
    let (hidden, bs) = if quick { (64, 256) } else { (256, 1024) };
    let config = SacConfig {
        hidden: vec![hidden, hidden],
        batch_size: bs,
        ..SacConfig::default()
    };
    let seeds: Vec<u64> = (0..m as u64).collect();
    let mut sac = Sac::new(b, config, o, a, &seeds)?;
    let obs = uniform(1, m * bs * o, -2.0, 2.0);
    let act = uniform(2, m * bs * a, -1.0, 1.0);
    let next = uniform(3, m * bs * o, -2.0, 2.0);
    let r = uniform(4, m * bs, -1.0, 1.0);
    let done = vec![false; m * bs];
    sac.update(b, &obs, &act, &next, &r, &done)?;
    let before = b.transfers();
    sac.update(b, &obs, &act, &next, &r, &done)?;
    Ok((
        format!("M = {m}, [{hidden}, {hidden}], batch {bs}"),
        b.transfers() - before,
    ))
}

/// One whole update of 12 HalfCheetah SAC agents (obs 17, act 6) at the quick preset's sizes
/// ([64, 64], batch 256) and, without `--quick`, the paper's ([256, 256], batch 1024), on the
/// CPU backend and on `gpu`, in GFLOP/s of [`Sac::update_flops`].
fn sac_update_cases(
    peak: &Peak,
    gpu: Option<&GpuBackend>,
    cfg: &BenchConfig,
) -> anyhow::Result<Vec<BenchCase>> {
    let mut sizes = vec![("quick", 64, 256)];
    if !cfg.quick {
        sizes.push(("paper", 256, 1024));
    }
    let mut out = Vec::new();
    for (preset, hidden, bs) in sizes {
        let cpu = sac_update_case(&CpuBackend::new(), preset, hidden, bs, cfg, Some(peak))?;
        let cpu_ms = cpu.ms_per_call;
        out.push(cpu);
        if let Some(g) = gpu {
            let mut row = sac_update_case(g, preset, hidden, bs, cfg, None)?;
            row.speedup_vs_cpu = Some(cpu_ms / row.ms_per_call);
            out.push(row);
        }
    }
    Ok(out)
}

fn sac_update_case<B: Backend>(
    b: &B,
    preset: &str,
    hidden: usize,
    bs: usize,
    cfg: &BenchConfig,
    peak: Option<&Peak>,
) -> anyhow::Result<BenchCase> {
    let (m, o, a) = (12, 17, 6);
    let config = SacConfig {
        hidden: vec![hidden, hidden],
        batch_size: bs,
        ..SacConfig::default()
    };
    let seeds: Vec<u64> = (0..m as u64).collect();
    let mut sac = Sac::new(b, config, o, a, &seeds)?;
    let obs = uniform(1, m * bs * o, -2.0, 2.0);
    let act = uniform(2, m * bs * a, -1.0, 1.0);
    let next = uniform(3, m * bs * o, -2.0, 2.0);
    let r = uniform(4, m * bs, -1.0, 1.0);
    let done = vec![false; m * bs];
    let flops = sac.update_flops();
    let measured = time(cfg.min_time, || {
        sac.update(b, &obs, &act, &next, &r, &done)?;
        sac.log_alpha(b).map(|_| ())
    })?;
    Ok(measured.row(
        format!("SAC update ({preset})"),
        format!("M={m}, B={bs}, [{hidden}, {hidden}]"),
        &b.name(),
        flops / 1e9,
        "GFLOP/s",
        peak,
    ))
}
