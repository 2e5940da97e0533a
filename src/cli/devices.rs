//! `contrairl-gpu devices`: lists the wgpu adapters, their backends and the limits that matter.

use crate::engine::devices::list;
use crate::engine::{select, DeviceRequest};

/// List GPU adapters (hardware and software) and what `--device auto` would choose.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Print the adapters as JSON.
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: &Args) -> anyhow::Result<()> {
    let adapters = list();
    let auto = select(DeviceRequest::Auto)?.describe();
    if args.json {
        let v = serde_json::json!({ "adapters": adapters, "auto": auto });
        println!("{}", serde_json::to_string_pretty(&v)?);
        return Ok(());
    }
    if adapters.is_empty() {
        println!("no wgpu adapters found");
    }
    for a in &adapters {
        println!(
            "{}{}",
            a.short(),
            if a.is_software {
                "  [software: --device software]"
            } else {
                ""
            }
        );
        println!("  driver: {}", a.driver);
        println!(
            "  max storage binding {} MiB, max buffer {} MiB, {} storage buffers/stage",
            a.max_storage_buffer_binding_size >> 20,
            a.max_buffer_size >> 20,
            a.max_storage_buffers_per_shader_stage
        );
        println!(
            "  workgroup storage {} KiB, {} invocations/workgroup, {} workgroups/dim",
            a.max_compute_workgroup_storage_size >> 10,
            a.max_compute_invocations_per_workgroup,
            a.max_compute_workgroups_per_dimension
        );
    }
    println!("--device auto → {auto}");
    Ok(())
}
