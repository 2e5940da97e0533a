//! A checkpoint write streams the replay from its own memory: the resident memory it adds at
//! its peak is at most 0.2× the replay's size (the whole write peaks at ≤ 1.2× the replay), and the
//! file loads back into the same buffer. It runs alone in a child process of the test binary
//! ([`alone`]): the peak is process-wide.

use contrairl_gpu::algo::sac::replay::{ReplayBuffer, Transition};
use contrairl_gpu::data::checkpoint::Checkpoint;
use contrairl_gpu::data::peak_memory;

use crate::common::alone;

/// Ant's sizes (105-d observations, 8 actions), 200k transitions ≈ 176 MB.
const OBS: usize = 105;
const ACT: usize = 8;
const ROWS: usize = 200_000;

fn filled_replay() -> ReplayBuffer {
    let mut rb = ReplayBuffer::new(OBS, ACT, ROWS);
    let mut obs = vec![0.0f64; OBS];
    let mut next = vec![0.0f64; OBS];
    let mut action = vec![0.0f32; ACT];
    for i in 0..ROWS {
        for (j, (o, n)) in obs.iter_mut().zip(next.iter_mut()).enumerate() {
            *o = ((i * 31 + j * 7) % 1000) as f64 * 1e-3 - 0.5;
            *n = *o + 1e-3;
        }
        for (j, a) in action.iter_mut().enumerate() {
            *a = ((i + j) % 200) as f32 * 0.01 - 1.0;
        }
        rb.push(&Transition {
            obs: &obs,
            action: &action,
            reward: i as f64 * 1e-4,
            next_obs: &next,
            terminated: i % 997 == 0,
            truncated: i % 1000 == 999,
            next_phase: (i % 1000) as f32 * 1e-3,
        });
    }
    rb
}

#[test]
fn a_checkpoint_write_adds_at_most_a_fifth_of_the_replay() {
    if !alone("checkpoint_memory::a_checkpoint_write_adds_at_most_a_fifth_of_the_replay") {
        return;
    }
    let rb = filled_replay();
    let bytes = rb.stored_bytes() as f64;
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("state.safetensors");
    let mut ck = Checkpoint::default();
    ck.meta("epoch", 1);
    let replay = rb.save_into(&mut ck, "replay.0.");
    let (saved, transient) =
        peak_memory::transient(|| ck.save_with(&path, &replay)).expect("Linux /proc");
    saved.unwrap();
    let ratio = transient as f64 / bytes;
    eprintln!(
        "replay {:.0} MB, write added {:.1} MB at its peak ({ratio:.3}x)",
        bytes / 1e6,
        transient as f64 / 1e6
    );
    assert!(
        ratio <= 0.2,
        "a checkpoint write added {ratio:.3}x the replay's size"
    );
    let file = std::fs::metadata(&path).unwrap().len() as f64;
    assert!(
        (file - bytes).abs() / bytes < 0.01,
        "file {file} B vs replay {bytes} B: not stored in its own precision"
    );

    let back = Checkpoint::load_verified(&path).unwrap();
    let mut get = |name: &str, len: usize| -> anyhow::Result<Vec<f32>> {
        let t = &back.tensors[&format!("replay.0.{name}")];
        assert!(len == usize::MAX || t.shape.iter().product::<usize>() == len);
        Ok(t.to_f32().into_owned())
    };
    let again = ReplayBuffer::from_arrays(OBS, ACT, ROWS, &mut get).unwrap();
    assert_eq!(again.len(), ROWS);
    for i in [0, 996, 997, 999, ROWS - 1] {
        assert_eq!(again.get(i), rb.get(i), "row {i}");
    }
}
