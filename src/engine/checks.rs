//! Shape validation shared by every backend: each kernel checks its buffers here first, so a
//! mismatch is the same clear error on the CPU and on the GPU. One public function per op
//! of [`Backend`](super::Backend), named after it, takes the op's dims and its buffers'
//! lengths in the op's argument order, so each op's shapes are stated once.

use super::error::{check_len, check_min_len, EngineError, Result};
use super::shapes::{
    check_linear_io, Act, CrossSpec, GatherDims, LinearDims, PairwiseSpec, ParamAt, PolicyDims,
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

fn gather(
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

fn group_ids(kernel: &'static str, groups: &[u32], n_groups: usize) -> Result<()> {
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

fn by_rows(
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

fn loss_slot(kernel: &'static str, loss: usize, at: usize) -> Result<()> {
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

pub fn pairwise_margin(
    spec: &PairwiseSpec,
    u: usize,
    factor: usize,
    phase: usize,
    du: usize,
    loss: usize,
    loss_at: usize,
) -> Result<()> {
    let k = "pairwise_margin";
    spec.validate(k)?;
    let s = || format!("(N={}, d={})", spec.n, spec.dim);
    check_len(k, "u (N, d)", u, spec.n * spec.dim, s)?;
    check_len(k, "du (N, d)", du, spec.n * spec.dim, s)?;
    check_len(k, "factor (N,)", factor, spec.n, s)?;
    check_len(k, "phase (N,)", phase, spec.n, s)?;
    loss_slot(k, loss, loss_at)
}

pub fn cross_margin(
    spec: &CrossSpec,
    ua: usize,
    ub: usize,
    dua: usize,
    dub: usize,
    loss: usize,
    loss_at: usize,
) -> Result<()> {
    let k = "cross_margin";
    spec.validate(k)?;
    let s = || format!("(|A|={}, |B|={}, d={})", spec.na, spec.nb, spec.dim);
    check_len(k, "ua (|A|, d)", ua, spec.na * spec.dim, s)?;
    check_len(k, "dua (|A|, d)", dua, spec.na * spec.dim, s)?;
    check_len(k, "ub (|B|, d)", ub, spec.nb * spec.dim, s)?;
    check_len(k, "dub (|B|, d)", dub, spec.nb * spec.dim, s)?;
    loss_slot(k, loss, loss_at)
}

fn same_len(kernel: &'static str, n: usize, bufs: &[(&'static str, usize)]) -> Result<()> {
    nonzero(kernel, "n", &[n])?;
    for &(what, len) in bufs {
        check_len(kernel, what, len, n, || format!("(n={n},)"))?;
    }
    Ok(())
}

/// Every buffer holds at least the first `n` elements a kernel touches.
fn prefix(kernel: &'static str, n: usize, bufs: &[(&'static str, usize)]) -> Result<()> {
    nonzero(kernel, "n", &[n])?;
    for &(what, len) in bufs {
        check_min_len(kernel, what, len, n, || format!("first {n} elements"))?;
    }
    Ok(())
}

fn policy(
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
fn agents(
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

fn concat(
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

pub fn write(buf: usize, data: usize) -> Result<()> {
    check_len("write", "data", data, buf, || "buffer length".into())
}

pub fn copy(src: usize, src_at: usize, dst: usize, dst_at: usize, len: usize) -> Result<()> {
    check_min_len("copy", "src", src, src_at + len, || {
        format!("{len} from {src_at}")
    })?;
    check_min_len("copy", "dst", dst, dst_at + len, || {
        format!("{len} at {dst_at}")
    })
}

/// The layers of an MLP's forward: one output per layer, layer `l` reading `inputs[l]` (the
/// input, then each earlier output) and writing `outputs[l]`.
pub fn mlp_forward(
    layers: &[(LinearDims, ParamAt, Act)],
    inputs: &[usize],
    params: usize,
    outputs: &[usize],
) -> Result<()> {
    check_len(
        "mlp_forward",
        "acts (one per layer)",
        outputs.len(),
        layers.len(),
        || format!("{} layers", layers.len()),
    )?;
    for (l, &(d, at, _)) in layers.iter().enumerate() {
        linear_forward(&d, inputs[l], params, at, outputs[l])?;
    }
    Ok(())
}

/// `ids` are the group ids where the host holds them (the CPU backend): each must be below
/// the group count.
pub fn gather_linear_forward(
    d: &GatherDims,
    x: usize,
    groups: usize,
    table: usize,
    y: usize,
    ids: Option<&[u32]>,
) -> Result<()> {
    let k = "gather_linear_forward";
    gather(k, d, x, groups, table, y)?;
    ids.map_or(Ok(()), |ids| group_ids(k, ids, d.groups))
}

/// `ids` as in [`gather_linear_forward`].
#[allow(clippy::too_many_arguments)]
pub fn gather_linear_backward(
    d: &GatherDims,
    x: usize,
    groups: usize,
    table: usize,
    y: usize,
    dy: usize,
    dtable: usize,
    dx: Option<usize>,
    ids: Option<&[u32]>,
) -> Result<()> {
    let k = "gather_linear_backward";
    gather(k, d, x, groups, table, y)?;
    if let Some(ids) = ids {
        group_ids(k, ids, d.groups)?;
    }
    check_len(k, "dy (N, out)", dy, y, || d.describe())?;
    check_len(k, "dtable", dtable, table, || d.describe())?;
    if let Some(dx) = dx {
        check_len(k, "dx (N, in)", dx, x, || d.describe())?;
    }
    Ok(())
}

pub fn l2_normalize(rows: usize, dim: usize, z: usize, u: usize, norms: usize) -> Result<()> {
    let bufs = [("z", z, dim), ("u", u, dim), ("norms", norms, 1)];
    by_rows("l2_normalize", rows, dim, &bufs)
}

pub fn l2_normalize_backward(
    rows: usize,
    dim: usize,
    u: usize,
    norms: usize,
    du: usize,
    dz: usize,
) -> Result<()> {
    let bufs = [
        ("u", u, dim),
        ("norms", norms, 1),
        ("du", du, dim),
        ("dz", dz, dim),
    ];
    by_rows("l2_normalize_backward", rows, dim, &bufs)
}

pub fn rowwise_dot(rows: usize, dim: usize, a: usize, b: usize, out: usize) -> Result<()> {
    let bufs = [("a", a, dim), ("b", b, dim), ("out", out, 1)];
    by_rows("rowwise_dot", rows, dim, &bufs)
}

pub fn rowwise_dot_backward(
    rows: usize,
    dim: usize,
    a: usize,
    b: usize,
    dout: usize,
    da: usize,
    db: usize,
) -> Result<()> {
    let bufs = [
        ("a", a, dim),
        ("b", b, dim),
        ("dout", dout, 1),
        ("da", da, dim),
        ("db", db, dim),
    ];
    by_rows("rowwise_dot_backward", rows, dim, &bufs)
}

pub fn concat_cols(
    rows: usize,
    da: usize,
    db: usize,
    a: usize,
    b: usize,
    out: usize,
) -> Result<()> {
    concat("concat_cols", rows, da, db, a, b, out)
}

pub fn split_cols(
    rows: usize,
    da: usize,
    db: usize,
    dout: usize,
    grad_a: usize,
    grad_b: usize,
) -> Result<()> {
    concat("split_cols", rows, da, db, grad_a, grad_b, dout)
}

/// A per-model loss: every buffer holds `models` blocks of `n`, and `loss` has a slot for
/// each model from `at` on.
fn per_model(
    kernel: &'static str,
    models: usize,
    n: usize,
    bufs: &[(&'static str, usize)],
    loss: usize,
    at: usize,
) -> Result<()> {
    same_len(kernel, models * n, bufs)?;
    loss_slot(kernel, loss, at + models - 1)
}

pub fn mse(
    models: usize,
    n: usize,
    pred: usize,
    target: usize,
    dpred: usize,
    loss: usize,
    at: usize,
) -> Result<()> {
    let bufs = [("pred", pred), ("target", target), ("dpred", dpred)];
    per_model("mse", models, n, &bufs, loss, at)
}

pub fn bce_logits(
    models: usize,
    n: usize,
    logits: usize,
    labels: usize,
    dlogits: usize,
    loss: usize,
    at: usize,
) -> Result<()> {
    let bufs = [("logits", logits), ("labels", labels), ("dlogits", dlogits)];
    per_model("bce_logits", models, n, &bufs, loss, at)
}

pub fn mean(models: usize, n: usize, x: usize, out: usize, at: usize) -> Result<()> {
    per_model("mean", models, n, &[("x", x)], out, at)
}

pub fn adam(params: usize, grads: usize, m: usize, v: usize) -> Result<()> {
    same_len("adam", params, &[("grads", grads), ("m", m), ("v", v)])
}

pub fn polyak(source: usize, target: usize) -> Result<()> {
    same_len("polyak", target, &[("source", source)])
}

pub fn axpy(n: usize, x: usize, y: usize) -> Result<()> {
    prefix("axpy", n, &[("x", x), ("y", y)])
}

pub fn policy_sample(
    d: &PolicyDims,
    seeds: usize,
    head: usize,
    actions: usize,
    noise: usize,
    log_prob: usize,
) -> Result<()> {
    let k = "policy_sample";
    same_len(k, d.models, &[("seeds (M,)", seeds)])?;
    let per_act = [("actions (M, B, A)", actions), ("noise (M, B, A)", noise)];
    policy(k, d, head, &per_act, &[("log_prob (M, B)", log_prob)])
}

pub fn policy_backward(
    d: &PolicyDims,
    head: usize,
    actions: usize,
    noise: usize,
    dactions: usize,
    dlog_prob: usize,
    dhead: usize,
) -> Result<()> {
    let k = "policy_backward";
    let per_act = [
        ("actions", actions),
        ("noise", noise),
        ("dactions", dactions),
    ];
    policy(k, d, head, &per_act, &[("dlog_prob", dlog_prob)])?;
    check_len(k, "dhead (M, B, 2A)", dhead, head, || d.describe())
}

pub fn vae_sample_kl(
    rows: usize,
    dim: usize,
    mu: usize,
    log_var: usize,
    eps: usize,
    z: usize,
    kl: usize,
) -> Result<()> {
    let bufs = [
        ("mu", mu, dim),
        ("log_var", log_var, dim),
        ("eps", eps, dim),
        ("z", z, dim),
        ("kl", kl, 1),
    ];
    by_rows("vae_sample_kl", rows, dim, &bufs)
}

#[allow(clippy::too_many_arguments)]
pub fn vae_sample_kl_backward(
    rows: usize,
    dim: usize,
    mu: usize,
    log_var: usize,
    eps: usize,
    dz: usize,
    dmu: usize,
    dlog_var: usize,
) -> Result<()> {
    let bufs = [
        ("mu", mu, dim),
        ("log_var", log_var, dim),
        ("eps", eps, dim),
        ("dz", dz, dim),
        ("dmu", dmu, dim),
        ("dlog_var", dlog_var, dim),
    ];
    by_rows("vae_sample_kl_backward", rows, dim, &bufs)
}

pub fn clamp_with_mask(n: usize, x: usize, mask: usize) -> Result<()> {
    same_len("clamp_with_mask", n, &[("x", x), ("mask", mask)])
}

pub fn tanh_slope(n: usize, h: usize, s: usize) -> Result<()> {
    same_len("tanh_slope", n, &[("h", h), ("s", s)])
}

pub fn tanh_slope_backward(n: usize, h: usize, s_bar: usize, a_bar: usize) -> Result<()> {
    let bufs = [("h", h), ("s_bar", s_bar), ("a_bar", a_bar)];
    same_len("tanh_slope_backward", n, &bufs)
}

pub fn mul(n: usize, a: usize, b: usize, out: usize) -> Result<()> {
    same_len("mul", n, &[("a", a), ("b", b), ("out", out)])
}

pub fn add_mul(n: usize, a: usize, b: usize, y: usize) -> Result<()> {
    same_len("add_mul", n, &[("a", a), ("b", b), ("y", y)])
}

pub fn scale(n: usize, x: usize) -> Result<()> {
    same_len("scale", n, &[("x", x)])
}

pub fn penalty_outer(
    rows: usize,
    dim: usize,
    g: usize,
    gbar: usize,
    loss: usize,
    loss_at: usize,
) -> Result<()> {
    let k = "penalty_outer";
    by_rows(k, rows, dim, &[("g", g, dim), ("gbar", gbar, dim)])?;
    loss_slot(k, loss, loss_at)
}

pub fn lerp_rows(
    rows: usize,
    dim: usize,
    alpha: usize,
    a: usize,
    b: usize,
    out: usize,
) -> Result<()> {
    let bufs = [
        ("alpha", alpha, 1),
        ("a", a, dim),
        ("b", b, dim),
        ("out", out, dim),
    ];
    by_rows("lerp_rows", rows, dim, &bufs)
}

pub fn smooth_target_actions(n: usize, actions: usize, noise: usize, out: usize) -> Result<()> {
    let bufs = [("actions", actions), ("noise", noise), ("out", out)];
    same_len("smooth_target_actions", n, &bufs)
}

pub fn sf_td_target(
    rows: usize,
    dim: usize,
    phi: usize,
    next1: usize,
    next2: usize,
    discount: usize,
    y: usize,
) -> Result<()> {
    let bufs = [
        ("phi", phi, dim),
        ("next1", next1, dim),
        ("next2", next2, dim),
        ("discount", discount, 1),
        ("y", y, dim),
    ];
    by_rows("sf_td_target", rows, dim, &bufs)
}

pub fn exp(n: usize, x: usize, out: usize) -> Result<()> {
    same_len("exp", n, &[("x", x), ("out", out)])
}

pub fn add_halves(n: usize, x: usize, out: usize) -> Result<()> {
    same_len("add_halves", n, &[("out (n,)", out)])?;
    same_len("add_halves", 2 * n, &[("x (2n,)", x)])
}
