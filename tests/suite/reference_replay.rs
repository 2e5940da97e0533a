//! Every Gymnasium v5 reference rollout in `../shared/reference` replays within 1e-6.

use contrairl_gpu::data::reference::{replay, ReferenceRollout};
use std::path::PathBuf;

const REPLAY_TOL: f64 = 1e-6;

fn reference_dir() -> Option<PathBuf> {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/reference/gymnasium-v5");
    dir.is_dir().then_some(dir)
}

#[test]
fn every_reference_rollout_replays_exactly() {
    let Some(dir) = reference_dir() else {
        contrairl_gpu::engine::testing::skip(
            "../shared/reference/gymnasium-v5 is absent; nothing to replay",
        );
        return;
    };
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "npz"))
        .collect();
    files.sort();
    assert!(
        files.len() >= 15,
        "expected the 15 reference files, found {}",
        files.len()
    );
    for f in &files {
        let r = ReferenceRollout::load(f).unwrap_or_else(|e| panic!("{e}"));
        let rep = replay(&r, &f.display().to_string()).unwrap_or_else(|e| panic!("{e}"));
        eprintln!(
            "{}: {} steps, obs err {:.2e}, reward err {:.2e}",
            f.display(),
            rep.steps,
            rep.max_obs_error,
            rep.max_reward_error
        );
        assert_eq!(
            rep.steps,
            r.steps,
            "{}: replayed fewer steps than recorded",
            f.display()
        );
        assert!(rep.within(REPLAY_TOL), "{}: {rep:?}", f.display());
    }
}
