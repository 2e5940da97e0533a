//! `contrairl-gpu report`: tables, learning curves and heat maps from run directories.

use std::path::PathBuf;

use clap::Parser;

/// Reads run directories (or directories that hold them) and writes a report.
#[derive(Parser, Debug)]
pub struct Args {
    /// Run directories, or directories holding run directories (searched at any depth).
    #[arg(required_unless_present = "fill", conflicts_with = "fill", num_args = 1..)]
    pub dirs: Vec<PathBuf>,
    /// Where the report goes: report.md, table.csv, runs.csv, contexts.csv, curves.csv, PNGs.
    #[arg(long, required_unless_present = "fill", conflicts_with = "fill")]
    pub out: Option<PathBuf>,
    /// Also report oracle runs (SAC on the ground-truth reward), left out by default.
    #[arg(long, conflicts_with = "fill")]
    pub include_oracle: bool,
    /// Regenerate the tables of this markdown file in place instead: every block
    /// `<!-- report: PATH … | KIND … -->` … `<!-- end report -->` gets the table of the runs
    /// it names (docs/sweeps-and-reports.md, Tables in documents).
    #[arg(long, value_name = "DOC")]
    pub fill: Option<PathBuf>,
    /// With --fill: change nothing, fail when a block differs from what its runs give.
    #[arg(long, requires = "fill")]
    pub check: bool,
}

pub fn run(a: &Args) -> anyhow::Result<()> {
    if let Some(doc) = &a.fill {
        let n = crate::report::fill::fill(doc, a.check)?;
        let verb = if a.check {
            "match their runs"
        } else {
            "filled"
        };
        println!("{}: {n} report blocks {verb}", doc.display());
        return Ok(());
    }
    let out = a.out.as_ref().expect("clap requires --out without --fill");
    let r = crate::report::write_report(&a.dirs, out, a.include_oracle)?;
    println!(
        "{} runs in {} groups{} → {}",
        r.runs.len(),
        r.groups.len(),
        if r.skipped_oracles > 0 {
            format!(" ({} oracle runs left out)", r.skipped_oracles)
        } else {
            String::new()
        },
        out.join("report.md").display()
    );
    for f in &r.files {
        println!("  {}", f.display());
    }
    Ok(())
}
