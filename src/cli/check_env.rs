//! `contrairl-gpu check-env FILE.npz...`: replay Gymnasium reference rollouts, report errors.

use crate::data::reference::{replay, ReferenceRollout};
use anyhow::Result;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Reference rollout files (format: docs/environments.md).
    #[arg(required = true)]
    pub files: Vec<PathBuf>,
    /// Largest accepted absolute error of observations and rewards.
    #[arg(long, default_value_t = 1e-6)]
    pub tol: f64,
}

pub fn run(args: &Args) -> Result<ExitCode> {
    let mut failed = 0;
    let w = args
        .files
        .iter()
        .map(|f| f.display().to_string().len())
        .max()
        .unwrap_or(4);
    println!(
        "{:<w$} {:>6} {:>12} {:>12}  result",
        "file", "steps", "max|obs|", "max|reward|"
    );
    for f in &args.files {
        let name = f.display().to_string();
        let result = ReferenceRollout::load(f).and_then(|r| replay(&r, &name).map(|rep| (r, rep)));
        match result {
            Ok((r, rep)) => {
                let ok = rep.within(args.tol) && rep.steps == r.steps;
                let verdict = if ok {
                    "ok".to_string()
                } else if rep.termination_mismatches > 0 {
                    format!(
                        "FAIL ({} termination flags differ)",
                        rep.termination_mismatches
                    )
                } else {
                    format!("FAIL (tolerance {:.0e})", args.tol)
                };
                println!(
                    "{name:<w$} {:>6} {:>12.3e} {:>12.3e}  {verdict}",
                    rep.steps, rep.max_obs_error, rep.max_reward_error
                );
                failed += usize::from(!ok);
            }
            Err(e) => {
                println!("{name:<w$} {:>6} {:>12} {:>12}  ERROR: {e}", "-", "-", "-");
                failed += 1;
            }
        }
    }
    if failed > 0 {
        eprintln!("{failed} of {} files failed", args.files.len());
        Ok(ExitCode::FAILURE)
    } else {
        Ok(ExitCode::SUCCESS)
    }
}
