//! SAC's entropy coefficient α of every agent (Haarnoja et al. 2018b, §5; SB3 `ent_coef =
//! "auto"`): log α on the backend, its Adam step on `J(α) = −log α (log π + H̄)`.
//!
//! Two forms of the same step. Where buffers live in host memory (the CPU backend) the step
//! is the host's f64 Adam it has always been (`ScalarAdam`), so CPU runs stay bit for bit
//! what they were; elsewhere it is the f32 kernel `entropy_coef_step` on the device, so an
//! update needs no readback. Checkpoints hold the f64 moments either way.

use crate::engine::{Backend, PolicyDims};

/// Plain Adam on one scalar (PyTorch `torch.optim.Adam`), in f64, for log α.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub(super) struct ScalarAdam {
    pub(super) m: f64,
    pub(super) v: f64,
    pub(super) t: i32,
}

impl ScalarAdam {
    fn step(&mut self, p: &mut f32, g: f32, lr: f32) {
        let (b1, b2, eps) = (0.9f64, 0.999f64, 1e-8f64);
        let g = g as f64;
        self.t += 1;
        self.m = b1 * self.m + (1.0 - b1) * g;
        self.v = b2 * self.v + (1.0 - b2) * g * g;
        let c1 = 1.0 - b1.powi(self.t);
        let c2 = 1.0 - b2.powi(self.t);
        *p -= (lr as f64 * (self.m / c1) / ((self.v / c2).sqrt() + eps)) as f32;
    }
}

/// log α of M agents and its optimiser state.
pub(super) struct EntropyCoef<B: Backend> {
    /// `log α`, `(M,)`.
    pub(super) log_alpha: B::Buf,
    /// The host's f64 Adam per agent (host-resident backends).
    host: Vec<ScalarAdam>,
    /// The device's f32 Adam moments `[m (M,) | v (M,)]` (other backends).
    device: B::Buf,
    /// Steps taken so far (Adam's t, the same for every agent).
    steps: u32,
}

impl<B: Backend> EntropyCoef<B> {
    pub(super) fn new(b: &B, models: usize, init_alpha: f32) -> crate::engine::Result<Self> {
        Ok(EntropyCoef {
            log_alpha: b.upload(&vec![init_alpha.ln(); models])?,
            host: vec![ScalarAdam::default(); models],
            device: b.zeros(2 * models)?,
            steps: 0,
        })
    }

    /// One step of every agent on `logp_pi (M, B)`; the loss (with log α before the step)
    /// into `alpha_loss (M,)`.
    pub(super) fn step(
        &mut self,
        b: &B,
        d: PolicyDims,
        lr: f32,
        target_entropy: f32,
        logp_pi: &B::Buf,
        alpha_loss: &mut B::Buf,
    ) -> crate::engine::Result<()> {
        self.steps += 1;
        if !b.host_resident() {
            return b.entropy_coef_step(
                d,
                self.steps,
                lr,
                target_entropy,
                logp_pi,
                &mut self.log_alpha,
                &mut self.device,
                alpha_loss,
            );
        }
        let bs = d.batch;
        let logp = b.read(logp_pi)?;
        let mut log_alpha = b.read(&self.log_alpha)?;
        let mut loss = vec![0.0f32; d.models];
        for agent in 0..d.models {
            let mean_lp = logp[agent * bs..(agent + 1) * bs].iter().sum::<f32>() / bs as f32;
            let g = -(mean_lp + target_entropy); // dJ/dlog α
            loss[agent] = -log_alpha[agent] * (mean_lp + target_entropy);
            self.host[agent].step(&mut log_alpha[agent], g, lr);
        }
        b.write(&mut self.log_alpha, &log_alpha)?;
        b.write(alpha_loss, &loss)
    }

    /// The optimiser state as `(M, 3)` rows `[m, v, t]` (f64).
    pub(super) fn adam_rows(&self, b: &B) -> crate::engine::Result<Vec<f64>> {
        if b.host_resident() {
            return Ok(self
                .host
                .iter()
                .flat_map(|a| [a.m, a.v, a.t as f64])
                .collect());
        }
        let mv = b.read(&self.device)?;
        let m = self.host.len();
        Ok((0..m)
            .flat_map(|k| [mv[k] as f64, mv[m + k] as f64, self.steps as f64])
            .collect())
    }

    /// Restores `log α (M,)` and the rows of [`EntropyCoef::adam_rows`].
    pub(super) fn restore(
        &mut self,
        b: &B,
        log_alpha: &[f32],
        rows: &[f64],
    ) -> crate::engine::Result<()> {
        b.write(&mut self.log_alpha, log_alpha)?;
        for (a, row) in self.host.iter_mut().zip(rows.chunks_exact(3)) {
            a.m = row[0];
            a.v = row[1];
            a.t = row[2] as i32;
        }
        self.steps = self.host.first().map_or(0, |a| a.t.max(0) as u32);
        let m = self.host.len();
        let mut mv = vec![0.0f32; 2 * m];
        for (k, a) in self.host.iter().enumerate() {
            mv[k] = a.m as f32;
            mv[m + k] = a.v as f32;
        }
        b.write(&mut self.device, &mv)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scalar_adam_first_step_is_lr_sign() {
        let mut p = 0.0f32;
        ScalarAdam::default().step(&mut p, 3.0, 1e-3);
        assert!((p + 1e-3).abs() < 1e-7, "{p}");
    }
}
