//! Every seed stream of a run, by name. Each stream mixes the run seed with a salt of its
//! own, so no two streams draw the same numbers; the salts are part of the results (a
//! changed salt changes every figure), so they stay as they are.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// Odd multiplier of the epoch in every method's per-epoch stream.
const EPOCH_MULTIPLIER: u64 = 0xA24B_AED4_963E_E407;

/// Whose per-epoch batches a stream draws ([`epoch_rng`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EpochStream {
    /// ConTraIRL's encoder batches (salt 0: the run seed as it is).
    Contrairl,
    /// C-AIRL's discriminator batches.
    CAirl,
    /// TraIRL's critic and VAE batches.
    Trairl,
    /// SFM's feature batches.
    Sfm,
}

impl EpochStream {
    fn salt(self) -> u64 {
        match self {
            EpochStream::Contrairl => 0,
            EpochStream::CAirl => 0xCA1B_0000_0000_0000,
            EpochStream::Trairl => 0x7A41_0000_0000_0000,
            EpochStream::Sfm => 0x5F30_0000_0000_0000,
        }
    }
}

/// A seeded RNG for a method's batches of one epoch (resumable: it depends on the run seed
/// and the epoch only).
pub fn epoch_rng(stream: EpochStream, seed: u64, epoch: usize) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(
        (seed ^ stream.salt()) ^ (epoch as u64).wrapping_mul(EPOCH_MULTIPLIER),
    )
}

/// The run loop's seed of stream `k` of a run with seed `seed`.
fn mix(seed: u64, k: u64) -> u64 {
    (seed ^ 0x51ED_270B_2DAA_8F6D)
        .wrapping_mul(0x9E37_79B9_7F4A_7C15)
        .wrapping_add(k.wrapping_mul(0xD6E8_FEB8_6659_FD93))
}

/// The env of context `context` (its MuJoCo model's noise and first resets).
pub fn env_seed(seed: u64, context: usize) -> u64 {
    mix(seed, context as u64)
}

/// The SAC (or TD3) agent of context `context`: network initialisation and action noise.
pub fn agent_seed(seed: u64, context: usize) -> u64 {
    mix(seed ^ 0x5AC, context as u64)
}

/// Every env's episode restart at the start of epoch `epoch` (1-based).
pub fn epoch_restart_seed(seed: u64, epoch: usize) -> u64 {
    mix(seed, 1_000_000 + epoch as u64)
}

/// Reset seed of the evaluation episodes of every epoch (the same each epoch, so epochs are
/// compared on the same start states).
pub fn eval_seed(seed: u64) -> u64 {
    mix(seed, 777)
}

/// The reward probe's episodes at the end of a run.
pub fn probe_seed(seed: u64) -> u64 {
    mix(seed, 4242)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn streams_differ_and_contrairl_keeps_the_plain_seed() {
        use rand::RngCore;
        let draw = |s: EpochStream| epoch_rng(s, 3, 2).next_u64();
        let all = [
            EpochStream::Contrairl,
            EpochStream::CAirl,
            EpochStream::Trairl,
            EpochStream::Sfm,
        ];
        for (i, a) in all.iter().enumerate() {
            for b in &all[i + 1..] {
                assert_ne!(draw(*a), draw(*b), "{a:?} and {b:?}");
            }
        }
        let plain = ChaCha8Rng::seed_from_u64(3 ^ 2u64.wrapping_mul(EPOCH_MULTIPLIER)).next_u64();
        assert_eq!(draw(EpochStream::Contrairl), plain);
        assert_ne!(env_seed(0, 1), agent_seed(0, 1));
        assert_ne!(eval_seed(0), probe_seed(0));
    }
}
