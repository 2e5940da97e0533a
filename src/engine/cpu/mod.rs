//! The CPU backend: the reference for every kernel and the fallback when there is no GPU.
//! Buffers are plain `Vec`s; work runs on rayon's global pool.

mod baselines;
mod cross;
mod elementwise;
mod gather;
pub mod gemm;
mod linear;
mod pairwise;
mod policy;
mod reduce;
mod sac;
mod simd_state;

pub use elementwise::{sigmoid, softplus, NORM_EPS};
pub use gemm::GemmLib;
pub use linear::dot;

use super::backend::Backend;
use super::checks;
use super::error::Result;
use super::shapes::{
    Act, AdamStep, CrossSpec, GatherDims, LinearDims, PairwiseSpec, ParamAt, PolicyDims, PolicyDraw,
};

/// The native multi-threaded backend.
#[derive(Clone, Debug)]
pub struct CpuBackend {
    gemm: GemmLib,
}

impl Default for CpuBackend {
    fn default() -> Self {
        Self::new()
    }
}

impl CpuBackend {
    /// The backend with the build's GEMM ([`GemmLib::BUILD`]).
    pub fn new() -> Self {
        Self::with_gemm(GemmLib::BUILD)
    }
    /// The backend with a given GEMM library (one of [`GemmLib::available`]).
    pub fn with_gemm(gemm: GemmLib) -> Self {
        assert!(
            GemmLib::available().contains(&gemm),
            "{gemm:?} GEMM is not linked in this build"
        );
        CpuBackend { gemm }
    }
    pub fn gemm(&self) -> GemmLib {
        self.gemm
    }
}

/// Two disjoint mutable regions of one buffer: `[a, a+la)` and `[b, b+lb)` (non-overlapping).
fn two_regions(
    buf: &mut [f32],
    a: usize,
    la: usize,
    b: usize,
    lb: usize,
) -> (&mut [f32], &mut [f32]) {
    if a < b {
        let (lo, hi) = buf.split_at_mut(b);
        (&mut lo[a..a + la], &mut hi[..lb])
    } else {
        let (lo, hi) = buf.split_at_mut(a);
        let (rb, ra) = (&mut lo[b..b + lb], &mut hi[..la]);
        (ra, rb)
    }
}

impl Backend for CpuBackend {
    type Buf = Vec<f32>;
    type Idx = Vec<u32>;

    fn name(&self) -> String {
        let threads = rayon::current_num_threads();
        let plural = if threads == 1 { "" } else { "s" };
        format!("cpu ({threads} thread{plural}, {} GEMM)", self.gemm.name())
    }
    fn upload(&self, data: &[f32]) -> Result<Vec<f32>> {
        Ok(data.to_vec())
    }
    fn upload_u32(&self, data: &[u32]) -> Result<Vec<u32>> {
        Ok(data.to_vec())
    }
    fn zeros(&self, len: usize) -> Result<Vec<f32>> {
        Ok(vec![0.0; len])
    }
    fn write(&self, buf: &mut Vec<f32>, data: &[f32]) -> Result<()> {
        checks::write(buf.len(), data.len())?;
        buf.copy_from_slice(data);
        Ok(())
    }
    fn read(&self, buf: &Vec<f32>) -> Result<Vec<f32>> {
        Ok(buf.clone())
    }
    fn len(&self, buf: &Vec<f32>) -> usize {
        buf.len()
    }
    fn idx_len(&self, idx: &Vec<u32>) -> usize {
        idx.len()
    }
    fn sync(&self) -> Result<()> {
        Ok(())
    }
    fn host_resident(&self) -> bool {
        true
    }
    fn copy(
        &self,
        src: &Vec<f32>,
        src_at: usize,
        dst: &mut Vec<f32>,
        dst_at: usize,
        len: usize,
    ) -> Result<()> {
        checks::copy(src.len(), src_at, dst.len(), dst_at, len)?;
        dst[dst_at..dst_at + len].copy_from_slice(&src[src_at..src_at + len]);
        Ok(())
    }
    fn fill_zero(&self, buf: &mut Vec<f32>) -> Result<()> {
        buf.fill(0.0);
        Ok(())
    }

    fn linear_forward(
        &self,
        d: LinearDims,
        act: Act,
        x: &Vec<f32>,
        params: &Vec<f32>,
        at: ParamAt,
        y: &mut Vec<f32>,
    ) -> Result<()> {
        checks::linear_forward(&d, x.len(), params.len(), at, y.len())?;
        linear::forward(self.gemm, d, act, x, params, at, y);
        Ok(())
    }

    fn mlp_forward(
        &self,
        layers: &[(LinearDims, ParamAt, Act)],
        params: &Vec<f32>,
        x: &Vec<f32>,
        acts: &mut [Vec<f32>],
    ) -> Result<()> {
        let inputs: Vec<usize> = std::iter::once(x.len())
            .chain(acts.iter().map(|a| a.len()))
            .collect();
        let outputs: Vec<usize> = acts.iter().map(|a| a.len()).collect();
        checks::mlp_forward(layers, &inputs, params.len(), &outputs)?;
        if layers.is_empty() {
            return Ok(());
        }
        linear::mlp_forward(self.gemm, layers, params, x, acts);
        Ok(())
    }

    fn linear_backward(
        &self,
        d: LinearDims,
        act: Act,
        x: &Vec<f32>,
        params: &Vec<f32>,
        at: ParamAt,
        y: &Vec<f32>,
        dy: &mut Vec<f32>,
        grads: Option<&mut Vec<f32>>,
        dx: Option<&mut Vec<f32>>,
    ) -> Result<()> {
        checks::linear_backward(
            &d,
            x.len(),
            params.len(),
            at,
            y.len(),
            dy.len(),
            grads.as_ref().map(|v| v.len()),
            dx.as_ref().map(|v| v.len()),
        )?;
        let weights = grads.map(|g| two_regions(g, at.w, d.w_len(), at.b, d.b_len()));
        linear::backward(
            self.gemm,
            d,
            act,
            x,
            params,
            at,
            y,
            dy,
            weights,
            dx.map(|v| v.as_mut_slice()),
        );
        Ok(())
    }

    fn gather_linear_forward(
        &self,
        d: GatherDims,
        act: Act,
        x: &Vec<f32>,
        groups: &Vec<u32>,
        table: &Vec<f32>,
        y: &mut Vec<f32>,
    ) -> Result<()> {
        checks::gather_linear_forward(
            &d,
            x.len(),
            groups.len(),
            table.len(),
            y.len(),
            Some(groups),
        )?;
        gather::forward(d, act, x, groups, table, y);
        Ok(())
    }

    fn gather_linear_backward(
        &self,
        d: GatherDims,
        act: Act,
        x: &Vec<f32>,
        groups: &Vec<u32>,
        table: &Vec<f32>,
        y: &Vec<f32>,
        dy: &mut Vec<f32>,
        dtable: &mut Vec<f32>,
        dx: Option<&mut Vec<f32>>,
    ) -> Result<()> {
        checks::gather_linear_backward(
            &d,
            x.len(),
            groups.len(),
            table.len(),
            y.len(),
            dy.len(),
            dtable.len(),
            dx.as_ref().map(|v| v.len()),
            Some(groups),
        )?;
        gather::backward(
            d,
            act,
            x,
            groups,
            table,
            y,
            dy,
            dtable,
            dx.map(|v| v.as_mut_slice()),
        );
        Ok(())
    }

    fn l2_normalize(
        &self,
        rows: usize,
        dim: usize,
        z: &Vec<f32>,
        u: &mut Vec<f32>,
        norms: &mut Vec<f32>,
    ) -> Result<()> {
        checks::l2_normalize(rows, dim, z.len(), u.len(), norms.len())?;
        elementwise::l2_normalize(dim, z, u, norms);
        Ok(())
    }

    fn l2_normalize_backward(
        &self,
        rows: usize,
        dim: usize,
        u: &Vec<f32>,
        norms: &Vec<f32>,
        du: &Vec<f32>,
        dz: &mut Vec<f32>,
    ) -> Result<()> {
        checks::l2_normalize_backward(rows, dim, u.len(), norms.len(), du.len(), dz.len())?;
        elementwise::l2_normalize_backward(dim, u, norms, du, dz);
        Ok(())
    }

    fn rowwise_dot(
        &self,
        rows: usize,
        dim: usize,
        a: &Vec<f32>,
        b: &Vec<f32>,
        out: &mut Vec<f32>,
    ) -> Result<()> {
        checks::rowwise_dot(rows, dim, a.len(), b.len(), out.len())?;
        elementwise::rowwise_dot(dim, a, b, out);
        Ok(())
    }

    fn rowwise_dot_backward(
        &self,
        rows: usize,
        dim: usize,
        a: &Vec<f32>,
        b: &Vec<f32>,
        dout: &Vec<f32>,
        da: &mut Vec<f32>,
        db: &mut Vec<f32>,
    ) -> Result<()> {
        checks::rowwise_dot_backward(rows, dim, a.len(), b.len(), dout.len(), da.len(), db.len())?;
        for r in 0..rows {
            for k in 0..dim {
                da[r * dim + k] = dout[r] * b[r * dim + k];
                db[r * dim + k] = dout[r] * a[r * dim + k];
            }
        }
        Ok(())
    }

    fn pairwise_margin(
        &self,
        spec: &PairwiseSpec,
        u: &Vec<f32>,
        factor: &Vec<u32>,
        phase: &Vec<f32>,
        du: &mut Vec<f32>,
        loss: &mut Vec<f32>,
        loss_at: usize,
    ) -> Result<()> {
        checks::pairwise_margin(
            spec,
            u.len(),
            factor.len(),
            phase.len(),
            du.len(),
            loss.len(),
            loss_at,
        )?;
        loss[loss_at] = pairwise::pairwise(spec, u, factor, phase, du);
        Ok(())
    }

    fn cross_margin(
        &self,
        spec: &CrossSpec,
        ua: &Vec<f32>,
        ub: &Vec<f32>,
        dua: &mut Vec<f32>,
        dub: &mut Vec<f32>,
        loss: &mut Vec<f32>,
        loss_at: usize,
    ) -> Result<()> {
        checks::cross_margin(
            spec,
            ua.len(),
            ub.len(),
            dua.len(),
            dub.len(),
            loss.len(),
            loss_at,
        )?;
        loss[loss_at] = cross::cross(spec, ua, ub, dua, dub);
        Ok(())
    }

    fn concat_cols(
        &self,
        rows: usize,
        da: usize,
        db: usize,
        a: &Vec<f32>,
        b: &Vec<f32>,
        out: &mut Vec<f32>,
    ) -> Result<()> {
        checks::concat_cols(rows, da, db, a.len(), b.len(), out.len())?;
        for ((o, ra), rb) in out
            .chunks_exact_mut(da + db)
            .zip(a.chunks_exact(da))
            .zip(b.chunks_exact(db))
        {
            o[..da].copy_from_slice(ra);
            o[da..].copy_from_slice(rb);
        }
        Ok(())
    }

    fn split_cols(
        &self,
        rows: usize,
        da: usize,
        db: usize,
        dout: &Vec<f32>,
        grad_a: &mut Vec<f32>,
        grad_b: &mut Vec<f32>,
    ) -> Result<()> {
        checks::split_cols(rows, da, db, dout.len(), grad_a.len(), grad_b.len())?;
        for ((o, ra), rb) in dout
            .chunks_exact(da + db)
            .zip(grad_a.chunks_exact_mut(da))
            .zip(grad_b.chunks_exact_mut(db))
        {
            ra.copy_from_slice(&o[..da]);
            rb.copy_from_slice(&o[da..]);
        }
        Ok(())
    }

    fn mse(
        &self,
        models: usize,
        n: usize,
        pred: &Vec<f32>,
        target: &Vec<f32>,
        dpred: &mut Vec<f32>,
        loss: &mut Vec<f32>,
        loss_at: usize,
    ) -> Result<()> {
        checks::mse(
            models,
            n,
            pred.len(),
            target.len(),
            dpred.len(),
            loss.len(),
            loss_at,
        )?;
        per_model_loss(
            n,
            pred,
            target,
            dpred,
            &mut loss[loss_at..],
            elementwise::mse,
        );
        Ok(())
    }

    fn bce_logits(
        &self,
        models: usize,
        n: usize,
        logits: &Vec<f32>,
        labels: &Vec<f32>,
        dlogits: &mut Vec<f32>,
        loss: &mut Vec<f32>,
        loss_at: usize,
    ) -> Result<()> {
        checks::bce_logits(
            models,
            n,
            logits.len(),
            labels.len(),
            dlogits.len(),
            loss.len(),
            loss_at,
        )?;
        per_model_loss(
            n,
            logits,
            labels,
            dlogits,
            &mut loss[loss_at..],
            elementwise::bce_logits,
        );
        Ok(())
    }

    fn mean(
        &self,
        models: usize,
        n: usize,
        x: &Vec<f32>,
        out: &mut Vec<f32>,
        out_at: usize,
    ) -> Result<()> {
        checks::mean(models, n, x.len(), out.len(), out_at)?;
        for (m, xm) in x.chunks(n).enumerate() {
            out[out_at + m] = elementwise::mean(xm);
        }
        Ok(())
    }

    fn adam(
        &self,
        step: &AdamStep,
        params: &mut Vec<f32>,
        grads: &Vec<f32>,
        m: &mut Vec<f32>,
        v: &mut Vec<f32>,
    ) -> Result<()> {
        checks::adam(params.len(), grads.len(), m.len(), v.len())?;
        elementwise::adam(step, params, grads, m, v);
        Ok(())
    }

    fn polyak(&self, tau: f32, source: &Vec<f32>, target: &mut Vec<f32>) -> Result<()> {
        checks::polyak(source.len(), target.len())?;
        elementwise::polyak(tau, source, target);
        Ok(())
    }

    fn axpy(&self, n: usize, alpha: f32, x: &Vec<f32>, y: &mut Vec<f32>) -> Result<()> {
        checks::axpy(n, x.len(), y.len())?;
        elementwise::axpy(alpha, &x[..n], &mut y[..n]);
        Ok(())
    }

    fn policy_sample(
        &self,
        d: PolicyDims,
        draw: PolicyDraw,
        seeds: &Vec<u32>,
        head: &Vec<f32>,
        actions: &mut Vec<f32>,
        noise: &mut Vec<f32>,
        log_prob: &mut Vec<f32>,
    ) -> Result<()> {
        checks::policy_sample(
            &d,
            seeds.len(),
            head.len(),
            actions.len(),
            noise.len(),
            log_prob.len(),
        )?;
        policy::sample(d, draw, seeds, head, actions, noise, log_prob);
        Ok(())
    }

    fn policy_backward(
        &self,
        d: PolicyDims,
        head: &Vec<f32>,
        actions: &Vec<f32>,
        noise: &Vec<f32>,
        dactions: &Vec<f32>,
        dlog_prob: &Vec<f32>,
        dhead: &mut Vec<f32>,
    ) -> Result<()> {
        checks::policy_backward(
            &d,
            head.len(),
            actions.len(),
            noise.len(),
            dactions.len(),
            dlog_prob.len(),
            dhead.len(),
        )?;
        policy::backward(d, head, actions, noise, dactions, dlog_prob, dhead);
        Ok(())
    }

    fn vae_sample_kl(
        &self,
        rows: usize,
        dim: usize,
        mu: &Vec<f32>,
        log_var: &Vec<f32>,
        eps: &Vec<f32>,
        z: &mut Vec<f32>,
        kl: &mut Vec<f32>,
    ) -> Result<()> {
        checks::vae_sample_kl(
            rows,
            dim,
            mu.len(),
            log_var.len(),
            eps.len(),
            z.len(),
            kl.len(),
        )?;
        baselines::vae_sample_kl(dim, mu, log_var, eps, z, kl);
        Ok(())
    }

    fn vae_sample_kl_backward(
        &self,
        rows: usize,
        dim: usize,
        w_kl: f32,
        mu: &Vec<f32>,
        log_var: &Vec<f32>,
        eps: &Vec<f32>,
        dz: &Vec<f32>,
        dmu: &mut Vec<f32>,
        dlog_var: &mut Vec<f32>,
    ) -> Result<()> {
        checks::vae_sample_kl_backward(
            rows,
            dim,
            mu.len(),
            log_var.len(),
            eps.len(),
            dz.len(),
            dmu.len(),
            dlog_var.len(),
        )?;
        baselines::vae_sample_kl_backward(w_kl, mu, log_var, eps, dz, dmu, dlog_var);
        Ok(())
    }

    fn clamp_with_mask(
        &self,
        n: usize,
        bound: f32,
        x: &mut Vec<f32>,
        mask: &mut Vec<f32>,
    ) -> Result<()> {
        checks::clamp_with_mask(n, x.len(), mask.len())?;
        baselines::clamp_with_mask(bound, x, mask);
        Ok(())
    }

    fn tanh_slope(&self, n: usize, h: &Vec<f32>, s: &mut Vec<f32>) -> Result<()> {
        checks::tanh_slope(n, h.len(), s.len())?;
        baselines::tanh_slope(h, s);
        Ok(())
    }

    fn tanh_slope_backward(
        &self,
        n: usize,
        h: &Vec<f32>,
        s_bar: &Vec<f32>,
        a_bar: &mut Vec<f32>,
    ) -> Result<()> {
        checks::tanh_slope_backward(n, h.len(), s_bar.len(), a_bar.len())?;
        baselines::tanh_slope_backward(h, s_bar, a_bar);
        Ok(())
    }

    fn mul(&self, n: usize, a: &Vec<f32>, b: &Vec<f32>, out: &mut Vec<f32>) -> Result<()> {
        checks::mul(n, a.len(), b.len(), out.len())?;
        baselines::mul(a, b, out);
        Ok(())
    }

    fn add_mul(
        &self,
        n: usize,
        alpha: f32,
        a: &Vec<f32>,
        b: &Vec<f32>,
        y: &mut Vec<f32>,
    ) -> Result<()> {
        checks::add_mul(n, a.len(), b.len(), y.len())?;
        baselines::add_mul(alpha, a, b, y);
        Ok(())
    }

    fn scale(&self, n: usize, alpha: f32, x: &mut Vec<f32>) -> Result<()> {
        checks::scale(n, x.len())?;
        baselines::scale(alpha, x);
        Ok(())
    }

    fn penalty_outer(
        &self,
        rows: usize,
        dim: usize,
        weight: f32,
        g: &Vec<f32>,
        gbar: &mut Vec<f32>,
        loss: &mut Vec<f32>,
        loss_at: usize,
    ) -> Result<()> {
        checks::penalty_outer(rows, dim, g.len(), gbar.len(), loss.len(), loss_at)?;
        loss[loss_at] = baselines::penalty_outer(dim, weight, g, gbar);
        Ok(())
    }

    fn lerp_rows(
        &self,
        rows: usize,
        dim: usize,
        alpha: &Vec<f32>,
        a: &Vec<f32>,
        b: &Vec<f32>,
        out: &mut Vec<f32>,
    ) -> Result<()> {
        checks::lerp_rows(rows, dim, alpha.len(), a.len(), b.len(), out.len())?;
        baselines::lerp_rows(dim, alpha, a, b, out);
        Ok(())
    }

    fn smooth_target_actions(
        &self,
        n: usize,
        sigma: f32,
        clip: f32,
        actions: &Vec<f32>,
        noise: &Vec<f32>,
        out: &mut Vec<f32>,
    ) -> Result<()> {
        checks::smooth_target_actions(n, actions.len(), noise.len(), out.len())?;
        baselines::smooth_target_actions(sigma, clip, actions, noise, out);
        Ok(())
    }

    fn sf_td_target(
        &self,
        rows: usize,
        dim: usize,
        phi: &Vec<f32>,
        next1: &Vec<f32>,
        next2: &Vec<f32>,
        discount: &Vec<f32>,
        y: &mut Vec<f32>,
    ) -> Result<()> {
        checks::sf_td_target(
            rows,
            dim,
            phi.len(),
            next1.len(),
            next2.len(),
            discount.len(),
            y.len(),
        )?;
        baselines::sf_td_target(dim, phi, next1, next2, discount, y);
        Ok(())
    }

    fn exp(&self, n: usize, x: &Vec<f32>, out: &mut Vec<f32>) -> Result<()> {
        checks::exp(n, x.len(), out.len())?;
        for (o, &v) in out.iter_mut().zip(x) {
            *o = v.exp();
        }
        Ok(())
    }

    fn sac_td_target(
        &self,
        d: PolicyDims,
        gamma: f32,
        q_next: &Vec<f32>,
        logp_next: &Vec<f32>,
        alpha: &Vec<f32>,
        rewards: &Vec<f32>,
        not_done: &Vec<f32>,
        y: &mut Vec<f32>,
    ) -> Result<()> {
        let bs = d.batch;
        checks::sac_td_target(
            &d,
            [
                q_next.len(),
                logp_next.len(),
                alpha.len(),
                rewards.len(),
                not_done.len(),
                y.len(),
            ],
        )?;
        sac::td_target(bs, gamma, q_next, logp_next, alpha, rewards, not_done, y);
        Ok(())
    }

    fn sac_critic_grad(
        &self,
        d: PolicyDims,
        q: &Vec<f32>,
        y: &Vec<f32>,
        dq: &mut Vec<f32>,
        critic_loss: &mut Vec<f32>,
        q_mean: &mut Vec<f32>,
    ) -> Result<()> {
        let bs = d.batch;
        checks::sac_critic_grad(
            &d,
            [q.len(), y.len(), dq.len(), critic_loss.len(), q_mean.len()],
        )?;
        sac::critic_grad(bs, q, y, dq, critic_loss, q_mean);
        Ok(())
    }

    fn sac_actor_grad(
        &self,
        d: PolicyDims,
        q_pi: &Vec<f32>,
        logp_pi: &Vec<f32>,
        alpha: &Vec<f32>,
        dq: &mut Vec<f32>,
        dlogp: &mut Vec<f32>,
        actor_loss: &mut Vec<f32>,
    ) -> Result<()> {
        let bs = d.batch;
        checks::sac_actor_grad(
            &d,
            [
                q_pi.len(),
                logp_pi.len(),
                alpha.len(),
                dq.len(),
                dlogp.len(),
                actor_loss.len(),
            ],
        )?;
        sac::actor_grad(bs, q_pi, logp_pi, alpha, dq, dlogp, actor_loss);
        Ok(())
    }

    fn entropy_coef_step(
        &self,
        d: PolicyDims,
        step: u32,
        lr: f32,
        target_entropy: f32,
        logp_pi: &Vec<f32>,
        log_alpha: &mut Vec<f32>,
        adam: &mut Vec<f32>,
        alpha_loss: &mut Vec<f32>,
    ) -> Result<()> {
        checks::entropy_coef_step(
            &d,
            [logp_pi.len(), log_alpha.len(), adam.len(), alpha_loss.len()],
        )?;
        sac::entropy_coef_step(
            d.batch,
            step,
            lr,
            target_entropy,
            logp_pi,
            log_alpha,
            adam,
            alpha_loss,
        );
        Ok(())
    }

    fn add_halves(&self, n: usize, x: &Vec<f32>, out: &mut Vec<f32>) -> Result<()> {
        checks::add_halves(n, x.len(), out.len())?;
        sac::add_halves(x, out);
        Ok(())
    }
}

/// Shared body of the per-model losses: `loss[m] = f(block m)` for each block of `n`
/// elements, `f` also writing the block's gradient.
fn per_model_loss(
    n: usize,
    x: &[f32],
    target: &[f32],
    grad: &mut [f32],
    loss: &mut [f32],
    f: fn(&[f32], &[f32], &mut [f32]) -> f32,
) {
    for (m, ((x, t), g)) in x
        .chunks(n)
        .zip(target.chunks(n))
        .zip(grad.chunks_mut(n))
        .enumerate()
    {
        loss[m] = f(x, t, g);
    }
}
