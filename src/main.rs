//! `contrairl-gpu` command-line entry point: parse, set up logging, run, map errors to exit codes.

use clap::Parser;

fn main() -> std::process::ExitCode {
    let cli = contrairl_gpu::cli::Cli::parse();
    contrairl_gpu::cli::init_logging(cli.verbose);
    match contrairl_gpu::cli::run(cli) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::from(2)
        }
    }
}
