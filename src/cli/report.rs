//! `contrairl-gpu report`: tables, learning curves and heat maps from run directories.

use std::path::PathBuf;

use clap::Parser;

/// Reads run directories (or directories that hold them) and writes a report.
#[derive(Parser, Debug)]
pub struct Args {
    /// Run directories, or directories holding run directories (searched at any depth).
    #[arg(required = true, num_args = 1..)]
    pub dirs: Vec<PathBuf>,
    /// Where the report goes: report.md, table.csv, runs.csv, contexts.csv, curves.csv, PNGs.
    #[arg(long)]
    pub out: PathBuf,
    /// Also report oracle runs (SAC on the ground-truth reward), left out by default.
    #[arg(long)]
    pub include_oracle: bool,
}

pub fn run(a: &Args) -> anyhow::Result<()> {
    let r = crate::report::write_report(&a.dirs, &a.out, a.include_oracle)?;
    println!(
        "{} runs in {} groups{} → {}",
        r.runs.len(),
        r.groups.len(),
        if r.skipped_oracles > 0 {
            format!(" ({} oracle runs left out)", r.skipped_oracles)
        } else {
            String::new()
        },
        a.out.join("report.md").display()
    );
    for f in &r.files {
        println!("  {}", f.display());
    }
    Ok(())
}
