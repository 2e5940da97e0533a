//! `contrairl-gpu envs`: the environments, factors and contexts with their splits.

use crate::envs::{ContextTable, EnvKind, Split};
use anyhow::Result;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Only this environment (e.g. `halfcheetah`, `Ant-v5`).
    #[arg(long)]
    pub env: Option<String>,
    /// Show this context table file instead of the built-in ones (format: assets/contexts/*.toml).
    #[arg(long)]
    pub contexts: Option<std::path::PathBuf>,
}

pub fn run(args: &Args) -> Result<()> {
    if let Some(path) = &args.contexts {
        let table = ContextTable::from_file(path)?;
        print_table(&table);
        return Ok(());
    }
    let kinds: Vec<EnvKind> = match &args.env {
        Some(name) => vec![name.parse()?],
        None => EnvKind::ALL.to_vec(),
    };
    for kind in kinds {
        println!(
            "{} ({}): obs {}, action {}, frame_skip {}",
            kind,
            kind.gym_id(),
            kind.obs_dim(),
            kind.action_dim(),
            kind.frame_skip()
        );
        match ContextTable::builtin(kind) {
            Ok(t) => print_table(&t),
            Err(_) => println!("  no contexts (not one of the paper's environments)\n"),
        }
    }
    Ok(())
}

fn print_table(table: &ContextTable) {
    {
        println!("  dynamics factors:");
        for d in &table.dynamics {
            let off = if d.disabled_joints.is_empty() {
                "nothing disabled".to_string()
            } else {
                format!("disables {}", d.disabled_joints.join(", "))
            };
            println!("    {:<36} {} ({off})", d.name, d.label);
        }
        println!("  goal factors:");
        for g in &table.goals {
            let speed = g
                .target_speed
                .map(|v| format!(", target speed {v} m/s"))
                .unwrap_or_default();
            println!(
                "    {:<36} {} (direction [{}, {}]{speed})",
                g.name, g.label, g.direction[0], g.direction[1]
            );
        }
        let n_target = table.of_split(Split::Target).count();
        println!(
            "  contexts ({} = {} dynamics x {} goals listed; {} source, {} target):",
            table.contexts.len(),
            table.dynamics.len(),
            table.goals.len(),
            table.contexts.len() - n_target,
            n_target
        );
        for c in &table.contexts {
            println!("    {:<3} {:<56} {}", c.id, c.name, c.split);
        }
        println!();
    }
}
