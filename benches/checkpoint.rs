//! Memory of the training state: the replay each env holds at the paper preset (computed
//! from the preset and the context tables), and one checkpoint write measured — the resident
//! memory it adds at its peak (Linux `/proc/self`) and its throughput.
//!
//!     cargo bench --bench checkpoint            # one Ant context at the paper's 500k rows
//!     CHECKPOINT_BENCH_ROWS=100000 cargo bench --bench checkpoint

use std::time::Instant;

use contrairl_gpu::algo::sac::replay::{ReplayBuffer, Transition};
use contrairl_gpu::data::checkpoint::Checkpoint;
use contrairl_gpu::data::peak_memory;
use contrairl_gpu::envs::{ContextTable, EnvKind};
use contrairl_gpu::irl::config::TrainConfig;

fn main() -> anyhow::Result<()> {
    let paper = TrainConfig::preset("paper")?;
    let rows = paper
        .policy
        .buffer_size
        .min(paper.run.epochs * paper.policy.updates_per_epoch);
    println!(
        "paper preset: {rows} transitions per context (min of buffer_size and epochs x env steps)"
    );
    println!("| env | contexts | bytes per transition | replay, all contexts |");
    println!("|---|---|---|---|");
    for kind in [
        EnvKind::Ant,
        EnvKind::HalfCheetah,
        EnvKind::Walker2d,
        EnvKind::Swimmer,
    ] {
        let contexts = ContextTable::builtin(kind)?.contexts.len();
        let row = ReplayBuffer::bytes_per_row(kind.obs_dim(), kind.action_dim());
        let total = (contexts * rows * row) as f64;
        println!("| {kind} | {contexts} | {row} | {:.2} GB |", total / 1e9);
    }

    let rows: usize = std::env::var("CHECKPOINT_BENCH_ROWS")
        .ok()
        .map(|v| v.parse())
        .transpose()?
        .unwrap_or(rows);
    let (o, a) = (EnvKind::Ant.obs_dim(), EnvKind::Ant.action_dim());
    let mut rb = ReplayBuffer::new(o, a, rows);
    let (obs, act) = (vec![0.25f64; o], vec![0.5f32; a]);
    for i in 0..rows {
        rb.push(&Transition {
            obs: &obs,
            action: &act,
            reward: i as f64,
            next_obs: &obs,
            terminated: false,
            truncated: i % 1000 == 999,
            next_phase: 0.5,
        });
    }
    let dir = tempfile::tempdir()?;
    let path = dir.path().join("state.safetensors");
    let mut ck = Checkpoint::default();
    let replay = rb.save_into(&mut ck, "replay.0.");
    let start = Instant::now();
    let (saved, added) = peak_memory::transient(|| ck.save_with(&path, &replay))?;
    saved?;
    let secs = start.elapsed().as_secs_f64();
    let bytes = rb.stored_bytes() as f64;
    println!(
        "write of one Ant replay, {rows} transitions ({:.0} MB): added {:.2} MB resident at its peak \
         ({:.4}x the replay; peak {:.3}x with the replay itself), {:.2} s ({:.0} MB/s, fsync included)",
        bytes / 1e6,
        added as f64 / 1e6,
        added as f64 / bytes,
        1.0 + added as f64 / bytes,
        secs,
        bytes / 1e6 / secs
    );
    Ok(())
}
