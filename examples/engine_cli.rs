//! The engine's two subcommands (`devices`, `bench`) until the main CLI wires them in:
//! `cargo run --release --example engine_cli -- bench --device cpu`. Compiles the very files
//! `src/cli/devices.rs` and `src/cli/bench.rs`.

use clap::{Parser, Subcommand};

/// Lets `crate::engine::…` in the CLI files resolve here as it does inside the library.
mod engine {
    pub use contrairl_gpu::engine::*;
}

#[path = "../src/cli/bench.rs"]
mod bench;
#[path = "../src/cli/devices.rs"]
mod devices;

#[derive(Parser)]
#[command(about = "contrairl-gpu compute engine: devices and benchmarks")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// List GPU adapters and what `--device auto` would choose.
    Devices(devices::Args),
    /// Benchmark the compute engine.
    Bench(bench::Args),
}

fn main() -> anyhow::Result<()> {
    match Cli::parse().command {
        Command::Devices(a) => devices::run(&a),
        Command::Bench(a) => bench::run(&a),
    }
}
