//! `contrairl-gpu` command-line entry point: parse, set up logging, run, map errors to exit codes.

use clap::Parser;

fn main() -> std::process::ExitCode {
    // Mesa's Vulkan drivers print "error: XDG_RUNTIME_DIR is invalid" on headless machines
    // where it is unset; it is harmless for compute, so give them a directory to look at.
    if std::env::var_os("XDG_RUNTIME_DIR").is_none() {
        std::env::set_var("XDG_RUNTIME_DIR", std::env::temp_dir());
    }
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
