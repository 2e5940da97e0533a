//! `contrairl-gpu bench`: times the engine's hot kernels on each backend side by side.

use std::time::Duration;

use anyhow::Context;

use crate::engine::bench::{run_bench, BenchConfig};
use crate::engine::DeviceRequest;

/// Benchmark the compute engine: pairwise loss (N = 4800, d = 4 and 2), encoders, SAC-sized MLPs.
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
    /// Run only these groups of cases: pairwise, encoder, mlp (repeatable; default all).
    #[arg(long, value_parser = ["pairwise", "encoder", "mlp"])]
    pub only: Vec<String>,
}

pub fn run(args: &Args) -> anyhow::Result<()> {
    let cfg = BenchConfig {
        device: args.device.parse::<DeviceRequest>()?,
        quick: args.quick,
        min_time: Duration::from_millis(args.min_time_ms),
        only: args.only.clone(),
    };
    let report = run_bench(&cfg).context("running the engine benchmark")?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print!("{}", report.to_table());
    }
    Ok(())
}
