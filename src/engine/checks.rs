//! Shape validation shared by every backend: each kernel checks its buffers here first, so a
//! mismatch is the same clear error on the CPU and on the GPU.

use super::error::{check_len, check_min_len, EngineError, Result};
use super::shapes::{
    check_linear_io, CrossSpec, GatherDims, LinearDims, PairwiseSpec, ParamAt, PolicyDims,
};

fn nonzero(kernel: &'static str, what: &str, dims: &[usize]) -> Result<()> {
    if dims.contains(&0) {
        return Err(EngineError::Invalid {
            kernel,
            message: format!("zero-sized dimension in {what}"),
        });
    }
    Ok(())
}

pub fn linear_forward(
    d: &LinearDims,
    x: usize,
    params: usize,
    at: ParamAt,
    y: usize,
) -> Result<()> {
    let k = "linear_forward";
    nonzero(k, &d.describe(), &[d.models, d.batch, d.inp, d.out])?;
    check_linear_io(k, d, x, y)?;
    at.check(k, "params", params, d)
}

#[allow(clippy::too_many_arguments)]
pub fn linear_backward(
    d: &LinearDims,
    x: usize,
    params: usize,
    at: ParamAt,
    y: usize,
    dy: usize,
    grads: Option<usize>,
    dx: Option<usize>,
) -> Result<()> {
    let k = "linear_backward";
    nonzero(k, &d.describe(), &[d.models, d.batch, d.inp, d.out])?;
    check_linear_io(k, d, x, y)?;
    at.check(k, "params", params, d)?;
    if let Some(grads) = grads {
        at.check(k, "grads", grads, d)?;
    }
    check_len(k, "dy", dy, d.y_len(), || d.describe())?;
    if let Some(dx) = dx {
        check_len(k, "dx", dx, d.x_len(), || d.describe())?;
    }
    let (w0, w1, b0, b1) = (at.w, at.w + d.w_len(), at.b, at.b + d.b_len());
    if w0 < b1 && b0 < w1 {
        return Err(EngineError::Invalid {
            kernel: k,
            message: format!("weights {w0}..{w1} and bias {b0}..{b1} overlap"),
        });
    }
    Ok(())
}

pub fn gather(
    kernel: &'static str,
    d: &GatherDims,
    x: usize,
    groups: usize,
    table: usize,
    y: usize,
) -> Result<()> {
    nonzero(kernel, &d.describe(), &[d.groups, d.batch, d.inp, d.out])?;
    let s = || d.describe();
    check_len(kernel, "x (N, in)", x, d.batch * d.inp, s)?;
    check_len(kernel, "groups (N,)", groups, d.batch, s)?;
    check_len(
        kernel,
        "table (G, out*in+out)",
        table,
        d.groups * d.row_len(),
        s,
    )?;
    check_len(kernel, "y (N, out)", y, d.batch * d.out, s)
}

pub fn group_ids(kernel: &'static str, groups: &[u32], n_groups: usize) -> Result<()> {
    if let Some((i, &g)) = groups
        .iter()
        .enumerate()
        .find(|(_, &g)| g as usize >= n_groups)
    {
        return Err(EngineError::Invalid {
            kernel,
            message: format!("group id {g} at sample {i} is not below the group count {n_groups}"),
        });
    }
    Ok(())
}

pub fn rows(
    kernel: &'static str,
    rows: usize,
    dim: usize,
    bufs: &[(&'static str, usize, usize)],
) -> Result<()> {
    nonzero(kernel, "(rows, dim)", &[rows, dim])?;
    for &(what, len, per_row) in bufs {
        check_len(kernel, what, len, rows * per_row, || {
            format!("(rows={rows}, dim={dim})")
        })?;
    }
    Ok(())
}

pub fn loss_slot(kernel: &'static str, loss: usize, at: usize) -> Result<()> {
    if at >= loss {
        return Err(EngineError::Shape {
            kernel,
            what: "loss",
            given: loss,
            expected: at + 1,
            shape: format!("loss written at index {at}"),
        });
    }
    Ok(())
}

pub fn pairwise(
    spec: &PairwiseSpec,
    u: usize,
    factor: usize,
    phase: usize,
    du: usize,
) -> Result<()> {
    let k = "pairwise_margin";
    spec.validate(k)?;
    let s = || format!("(N={}, d={})", spec.n, spec.dim);
    check_len(k, "u (N, d)", u, spec.n * spec.dim, s)?;
    check_len(k, "du (N, d)", du, spec.n * spec.dim, s)?;
    check_len(k, "factor (N,)", factor, spec.n, s)?;
    check_len(k, "phase (N,)", phase, spec.n, s)
}

pub fn cross(spec: &CrossSpec, ua: usize, ub: usize, dua: usize, dub: usize) -> Result<()> {
    let k = "cross_margin";
    spec.validate(k)?;
    let s = || format!("(|A|={}, |B|={}, d={})", spec.na, spec.nb, spec.dim);
    check_len(k, "ua (|A|, d)", ua, spec.na * spec.dim, s)?;
    check_len(k, "dua (|A|, d)", dua, spec.na * spec.dim, s)?;
    check_len(k, "ub (|B|, d)", ub, spec.nb * spec.dim, s)?;
    check_len(k, "dub (|B|, d)", dub, spec.nb * spec.dim, s)
}

pub fn same_len(kernel: &'static str, n: usize, bufs: &[(&'static str, usize)]) -> Result<()> {
    nonzero(kernel, "n", &[n])?;
    for &(what, len) in bufs {
        check_len(kernel, what, len, n, || format!("(n={n},)"))?;
    }
    Ok(())
}

/// Every buffer holds at least the first `n` elements a kernel touches.
pub fn prefix(kernel: &'static str, n: usize, bufs: &[(&'static str, usize)]) -> Result<()> {
    nonzero(kernel, "n", &[n])?;
    for &(what, len) in bufs {
        check_min_len(kernel, what, len, n, || format!("first {n} elements"))?;
    }
    Ok(())
}

pub fn policy(
    kernel: &'static str,
    d: &PolicyDims,
    head: usize,
    per_act: &[(&'static str, usize)],
    per_row: &[(&'static str, usize)],
) -> Result<()> {
    nonzero(kernel, &d.describe(), &[d.models, d.batch, d.act_dim])?;
    let s = || d.describe();
    check_len(kernel, "head (M, B, 2A)", head, d.rows() * 2 * d.act_dim, s)?;
    for &(what, len) in per_act {
        check_len(kernel, what, len, d.rows() * d.act_dim, s)?;
    }
    for &(what, len) in per_row {
        check_len(kernel, what, len, d.rows(), s)?;
    }
    Ok(())
}

/// SAC's per-update buffers: each holds `M · per_agent` elements (`per_agent` = 2B for the
/// twin critics' `(2M, B)`, B for `(M, B)`, 1 for `(M,)`).
pub fn agents(
    kernel: &'static str,
    d: &PolicyDims,
    bufs: &[(&'static str, usize, usize)],
) -> Result<()> {
    nonzero(kernel, "(M, B)", &[d.models, d.batch])?;
    for &(what, len, per_agent) in bufs {
        check_len(kernel, what, len, d.models * per_agent, || {
            format!("(M={}, B={})", d.models, d.batch)
        })?;
    }
    Ok(())
}

/// `sac_td_target`'s buffers: `[q_next, logp_next, alpha, rewards, not_done, y]` lengths.
pub fn sac_td_target(d: &PolicyDims, lens: [usize; 6]) -> Result<()> {
    let [q_next, logp_next, alpha, rewards, not_done, y] = lens;
    let bs = d.batch;
    agents(
        "sac_td_target",
        d,
        &[
            ("q_next (2M, B)", q_next, 2 * bs),
            ("logp_next (M, B)", logp_next, bs),
            ("alpha (M,)", alpha, 1),
            ("rewards (M, B)", rewards, bs),
            ("not_done (M, B)", not_done, bs),
            ("y (M, B)", y, bs),
        ],
    )
}

/// `sac_critic_grad`'s buffers: `[q, y, dq, critic_loss, q_mean]` lengths.
pub fn sac_critic_grad(d: &PolicyDims, lens: [usize; 5]) -> Result<()> {
    let [q, y, dq, critic_loss, q_mean] = lens;
    let bs = d.batch;
    agents(
        "sac_critic_grad",
        d,
        &[
            ("q (2M, B)", q, 2 * bs),
            ("y (M, B)", y, bs),
            ("dq (2M, B)", dq, 2 * bs),
            ("critic_loss (M,)", critic_loss, 1),
            ("q_mean (M,)", q_mean, 1),
        ],
    )
}

/// `sac_actor_grad`'s buffers: `[q_pi, logp_pi, alpha, dq, dlogp, actor_loss]` lengths.
pub fn sac_actor_grad(d: &PolicyDims, lens: [usize; 6]) -> Result<()> {
    let [q_pi, logp_pi, alpha, dq, dlogp, actor_loss] = lens;
    let bs = d.batch;
    agents(
        "sac_actor_grad",
        d,
        &[
            ("q_pi (2M, B)", q_pi, 2 * bs),
            ("logp_pi (M, B)", logp_pi, bs),
            ("alpha (M,)", alpha, 1),
            ("dq (2M, B)", dq, 2 * bs),
            ("dlogp (M, B)", dlogp, bs),
            ("actor_loss (M,)", actor_loss, 1),
        ],
    )
}

/// `entropy_coef_step`'s buffers: `[logp_pi, log_alpha, adam, alpha_loss]` lengths.
pub fn entropy_coef_step(d: &PolicyDims, lens: [usize; 4]) -> Result<()> {
    let [logp_pi, log_alpha, adam, alpha_loss] = lens;
    agents(
        "entropy_coef_step",
        d,
        &[
            ("logp_pi (M, B)", logp_pi, d.batch),
            ("log_alpha (M,)", log_alpha, 1),
            ("adam (2M,)", adam, 2),
            ("alpha_loss (M,)", alpha_loss, 1),
        ],
    )
}

pub fn concat(
    kernel: &'static str,
    rows: usize,
    da: usize,
    db: usize,
    a: usize,
    b: usize,
    joined: usize,
) -> Result<()> {
    nonzero(kernel, "(rows, da, db)", &[rows, da, db])?;
    let s = || format!("(rows={rows}, da={da}, db={db})");
    check_len(kernel, "a (rows, da)", a, rows * da, s)?;
    check_len(kernel, "b (rows, db)", b, rows * db, s)?;
    check_len(
        kernel,
        "joined (rows, da + db)",
        joined,
        rows * (da + db),
        s,
    )
}
