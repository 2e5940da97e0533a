//! The oracle of a protocol: SAC on the ground-truth reward with the same env, contexts,
//! epochs, seed, evaluation and SAC settings, trained once into the oracle cache and reused by
//! every method and ablation of that protocol.

use std::path::PathBuf;

use crate::data::write_atomic;
use crate::engine::Backend;
use crate::irl::config::{RewardKind, TrainConfig};
use crate::irl::eval::metrics::read_rows;
use crate::irl::eval::scores::{last_epochs_mean, load_oracle, oracle_dir, oracle_key, Oracle};
use crate::irl::method::Method;

use super::dir::RunSpec;
use super::{resume, train_new, Progress};

/// The oracle of the protocol `(spec, config)`: SAC on the ground-truth reward with the same
/// env, contexts, epochs, seed, evaluation and SAC settings, trained once into the oracle
/// cache (`<cache>/<key>/`, resumed if interrupted) and reused by every method and ablation
/// with that protocol. Returns it with the directory it lives in.
pub fn train_oracle<B: Backend>(
    b: &B,
    spec: &RunSpec,
    config: &TrainConfig,
    progress: &mut dyn Progress,
) -> anyhow::Result<(Oracle, PathBuf)> {
    let mut config = config.clone();
    config.run.reward = RewardKind::GroundTruth;
    // the oracle trains on the env's reward, which is never shifted
    config.run.reward_shift = 0.0;
    // the same oracle run whichever method asks for it (its reward model is never trained)
    let spec = &RunSpec {
        method: Method::default(),
        ..spec.clone()
    };
    let key = oracle_key(&spec.env, spec.contexts.as_deref(), &config);
    let cache = spec.oracle_cache();
    let dir = oracle_dir(&cache, &key);
    if let Some(o) = load_oracle(&cache, &key)? {
        return Ok((o, dir));
    }
    if dir.join("run.toml").exists() {
        resume(b, &dir, None, progress)?;
    } else {
        train_new(b, &dir, spec, &config, progress)?;
    }
    let rows = read_rows(&dir.join("metrics.jsonl"))?;
    let oracle = Oracle {
        key,
        env: spec.env.clone(),
        epochs: config.run.epochs,
        score_epochs: config.run.score_epochs,
        returns: last_epochs_mean(&rows, config.run.score_epochs),
    };
    write_atomic(
        &dir.join("oracle.json"),
        serde_json::to_string_pretty(&oracle)?.as_bytes(),
    )?;
    Ok((oracle, dir))
}
