//! Central finite-difference checks of every backward on the CPU backend: each kernel's
//! analytic gradient of a scalar objective `L = Σ r·output` (random `r`) against
//! `(L(x + h) − L(x − h)) / 2h`, with the objective accumulated in f64 — the baselines'
//! pieces included: the VAE sample + KL (with the log-variance clamp's mask),
//! the tanh slope and the gradient penalty's outer piece.

use contrairl_gpu::engine::nn::{Mlp, MlpSpec};
use contrairl_gpu::engine::testing::*;
use contrairl_gpu::engine::{
    Act, Backend, CpuBackend, CrossSpec, GatherDims, PairwiseSpec, PolicyDims, PolicyDraw,
};

/// Numerical gradient of `f` at `x` for the coordinates `idx`.
fn numeric(f: &dyn Fn(&[f32]) -> f64, x: &[f32], idx: &[usize], h: f32) -> Vec<f64> {
    idx.iter()
        .map(|&i| {
            let mut xp = x.to_vec();
            xp[i] += h;
            let mut xm = x.to_vec();
            xm[i] -= h;
            (f(&xp) - f(&xm)) / (xp[i] as f64 - xm[i] as f64)
        })
        .collect()
}

fn project(r: &[f32], y: &[f32]) -> f64 {
    r.iter().zip(y).map(|(&a, &b)| a as f64 * b as f64).sum()
}

fn check(what: &str, analytic: &[f32], f: &dyn Fn(&[f32]) -> f64, x: &[f32], h: f32) {
    let idx: Vec<usize> = (0..x.len()).collect();
    let num = numeric(f, x, &idx, h);
    assert_close(what, analytic, &num, TOL_FD);
}

#[test]
fn mlp_backward_matches_finite_differences() {
    let b = CpuBackend::new();
    let spec = MlpSpec {
        models: 2,
        sizes: vec![5, 7, 6, 3],
        hidden: Act::Tanh,
        output: Act::Identity,
    };
    let batch = 4;
    let x = uniform(1, 2 * batch * 5, -1.0, 1.0);
    let r = uniform(2, 2 * batch * 3, -1.0, 1.0);
    let p0 = spec.init_params(3);
    let objective = |p: &[f32], x: &[f32]| {
        let mut net = Mlp::with_params(&b, spec.clone(), batch, p.to_vec()).unwrap();
        net.forward(&b, &x.to_vec()).unwrap();
        project(&r, net.output())
    };
    let mut net = Mlp::with_params(&b, spec.clone(), batch, p0.clone()).unwrap();
    net.forward(&b, &x).unwrap();
    let mut dx = vec![0.0; x.len()];
    net.backward(&b, &x, &r, Some(&mut dx)).unwrap();
    check("mlp dparams", &net.grads, &|p| objective(p, &x), &p0, 1e-3);
    check("mlp dx", &dx, &|xv| objective(&p0, xv), &x, 1e-3);
}

#[test]
fn gather_backward_matches_finite_differences() {
    let b = CpuBackend::new();
    let d = GatherDims {
        groups: 3,
        batch: 11,
        inp: 4,
        out: 5,
    };
    let x = uniform(4, d.batch * d.inp, -1.0, 1.0);
    let ids = ints(5, d.batch, 3);
    let t = uniform(6, d.groups * d.row_len(), -0.5, 0.5);
    let r = uniform(7, d.batch * d.out, -1.0, 1.0);
    let fwd = |x: &[f32], t: &[f32]| {
        let mut y = vec![0.0; d.batch * d.out];
        b.gather_linear_forward(d, Act::Tanh, &x.to_vec(), &ids, &t.to_vec(), &mut y)
            .unwrap();
        project(&r, &y)
    };
    let mut y = vec![0.0; d.batch * d.out];
    b.gather_linear_forward(d, Act::Tanh, &x, &ids, &t, &mut y)
        .unwrap();
    let (mut dy, mut dt, mut dx) = (r.clone(), vec![0.0; t.len()], vec![0.0; x.len()]);
    b.gather_linear_backward(
        d,
        Act::Tanh,
        &x,
        &ids,
        &t,
        &y,
        &mut dy,
        &mut dt,
        Some(&mut dx),
    )
    .unwrap();
    check("gather dtable", &dt, &|tv| fwd(&x, tv), &t, 1e-3);
    check("gather dx", &dx, &|xv| fwd(xv, &t), &x, 1e-3);
}

#[test]
fn rowwise_dot_backward_matches_finite_differences() {
    let b = CpuBackend::new();
    let (rows, dim) = (5, 3);
    let x = uniform(20, rows * dim, -1.0, 1.0);
    let y = uniform(21, rows * dim, -1.0, 1.0);
    let r = uniform(22, rows, -1.0, 1.0);
    let f = |x: &[f32], y: &[f32]| {
        let mut s = vec![0.0; rows];
        b.rowwise_dot(rows, dim, &x.to_vec(), &y.to_vec(), &mut s)
            .unwrap();
        project(&r, &s)
    };
    let (mut dx, mut dy) = (vec![0.0; rows * dim], vec![0.0; rows * dim]);
    b.rowwise_dot_backward(rows, dim, &x, &y, &r, &mut dx, &mut dy)
        .unwrap();
    check("rowwise dot da", &dx, &|xv| f(xv, &y), &x, 1e-3);
    check("rowwise dot db", &dy, &|yv| f(&x, yv), &y, 1e-3);
}

#[test]
fn l2_normalize_backward_matches_finite_differences() {
    let b = CpuBackend::new();
    let (rows, dim) = (7, 4);
    let z = uniform(8, rows * dim, -1.0, 1.0);
    let r = uniform(9, rows * dim, -1.0, 1.0);
    let f = |z: &[f32]| {
        let (mut u, mut n) = (vec![0.0; rows * dim], vec![0.0; rows]);
        b.l2_normalize(rows, dim, &z.to_vec(), &mut u, &mut n)
            .unwrap();
        project(&r, &u)
    };
    let (mut u, mut n, mut dz) = (
        vec![0.0; rows * dim],
        vec![0.0; rows],
        vec![0.0; rows * dim],
    );
    b.l2_normalize(rows, dim, &z, &mut u, &mut n).unwrap();
    b.l2_normalize_backward(rows, dim, &u, &n, &r, &mut dz)
        .unwrap();
    check("l2 dz", &dz, &f, &z, 1e-3);
}

/// The pairwise loss composed with the normalisation, `L(z) = pairwise(z/‖z‖)`: the analytic
/// dL/dz against finite differences. The loss has kinks where `sim = ε`; coordinates whose
/// rows have a pair within `10 h` of a kink are skipped (at most a fifth of them).
#[test]
fn pairwise_backward_matches_finite_differences() {
    let b = CpuBackend::new();
    let (n, d) = (12, 4);
    let spec = PairwiseSpec::paper(n, d);
    let z = uniform(10, n * d, -1.0, 1.0);
    let factor = ints(11, n, 2);
    let phase: Vec<f32> = ints(12, n, 10).iter().map(|&k| k as f32 / 9.0).collect();
    let loss_of = |z: &[f32]| -> (f64, Vec<f32>) {
        let (mut u, mut nrm) = (vec![0.0; n * d], vec![0.0; n]);
        b.l2_normalize(n, d, &z.to_vec(), &mut u, &mut nrm).unwrap();
        let (mut du, mut l) = (vec![0.0; n * d], vec![0.0; 1]);
        b.pairwise_margin(&spec, &u, &factor, &phase, &mut du, &mut l, 0)
            .unwrap();
        let mut dz = vec![0.0; n * d];
        b.l2_normalize_backward(n, d, &u, &nrm, &du, &mut dz)
            .unwrap();
        (l[0] as f64, dz)
    };
    let (_, dz) = loss_of(&z);
    let h = 5e-4f32;
    let (mut u, mut nrm) = (vec![0.0; n * d], vec![0.0; n]);
    b.l2_normalize(n, d, &z, &mut u, &mut nrm).unwrap();
    let near_kink = |i: usize| {
        (0..n).filter(|&j| j != i).any(|j| {
            let sim: f32 = (0..d).map(|k| u[i * d + k] * u[j * d + k]).sum();
            let same = factor[i] == factor[j];
            let dp = (phase[i] - phase[j]).abs();
            let eps = if same {
                spec.margin(dp)
            } else {
                spec.diff_margin
            };
            !(same && dp < spec.delta) && (sim - eps).abs() < 10.0 * h
        })
    };
    let idx: Vec<usize> = (0..n * d).filter(|&c| !near_kink(c / d)).collect();
    assert!(
        idx.len() * 5 >= n * d * 4,
        "too many coordinates near kinks: {}",
        n * d - idx.len()
    );
    let num = numeric(&|zv| loss_of(zv).0, &z, &idx, h);
    let got: Vec<f32> = idx.iter().map(|&c| dz[c]).collect();
    assert_close(
        "pairwise dz",
        &got,
        &num,
        Tol {
            rel: 2e-2,
            abs: 2e-4,
        },
    );
}

#[test]
fn cross_backward_matches_finite_differences() {
    let b = CpuBackend::new();
    let spec = CrossSpec {
        na: 6,
        nb: 5,
        dim: 3,
        margin: -0.2,
    };
    let ua = uniform(13, 18, -1.0, 1.0);
    let ub = uniform(14, 15, -1.0, 1.0);
    let f = |a: &[f32], bb: &[f32]| {
        let (mut da, mut db, mut l) = (vec![0.0; 18], vec![0.0; 15], vec![0.0]);
        b.cross_margin(
            &spec,
            &a.to_vec(),
            &bb.to_vec(),
            &mut da,
            &mut db,
            &mut l,
            0,
        )
        .unwrap();
        l[0] as f64
    };
    let (mut da, mut db, mut l) = (vec![0.0; 18], vec![0.0; 15], vec![0.0]);
    b.cross_margin(&spec, &ua, &ub, &mut da, &mut db, &mut l, 0)
        .unwrap();
    assert!(l[0] > 0.0, "the margin must make some pairs active");
    check("cross dua", &da, &|a| f(a, &ub), &ua, 1e-3);
    check("cross dub", &db, &|bb| f(&ua, bb), &ub, 1e-3);
}

#[test]
fn mse_and_bce_backward_match_finite_differences() {
    let b = CpuBackend::new();
    let n = 9;
    let x = uniform(15, n, -3.0, 3.0);
    let y = uniform(16, n, 0.0, 1.0);
    let mse = |x: &[f32]| {
        let (mut g, mut l) = (vec![0.0; n], vec![0.0]);
        b.mse(1, n, &x.to_vec(), &y, &mut g, &mut l, 0).unwrap();
        l[0] as f64
    };
    let bce = |x: &[f32]| {
        let (mut g, mut l) = (vec![0.0; n], vec![0.0]);
        b.bce_logits(1, n, &x.to_vec(), &y, &mut g, &mut l, 0)
            .unwrap();
        l[0] as f64
    };
    let (mut g, mut l) = (vec![0.0; n], vec![0.0]);
    b.mse(1, n, &x, &y, &mut g, &mut l, 0).unwrap();
    check("dmse", &g, &mse, &x, 1e-2);
    b.bce_logits(1, n, &x, &y, &mut g, &mut l, 0).unwrap();
    check("dbce", &g, &bce, &x, 1e-2);
}

#[test]
fn policy_backward_matches_finite_differences() {
    let b = CpuBackend::new();
    let d = PolicyDims {
        models: 2,
        batch: 3,
        act_dim: 2,
    };
    let draw = PolicyDraw {
        counter: 1,
        deterministic: false,
    };
    let seeds = vec![3u32, 4];
    let mut head = uniform(17, d.rows() * 4, -1.0, 1.0);
    for r in 0..d.rows() {
        for k in 0..2 {
            head[r * 4 + 2 + k] -= 0.5; // log_std in (-1.5, 0.5)
        }
    }
    let ra = uniform(18, d.rows() * 2, -1.0, 1.0);
    let rl = uniform(19, d.rows(), -1.0, 1.0);
    let f = |h: &[f32]| {
        let (mut a, mut e, mut lp) = (
            vec![0.0; d.rows() * 2],
            vec![0.0; d.rows() * 2],
            vec![0.0; d.rows()],
        );
        b.policy_sample(d, draw, &seeds, &h.to_vec(), &mut a, &mut e, &mut lp)
            .unwrap();
        project(&ra, &a) + project(&rl, &lp)
    };
    let (mut a, mut e, mut lp) = (
        vec![0.0; d.rows() * 2],
        vec![0.0; d.rows() * 2],
        vec![0.0; d.rows()],
    );
    b.policy_sample(d, draw, &seeds, &head, &mut a, &mut e, &mut lp)
        .unwrap();
    let mut dh = vec![0.0; head.len()];
    b.policy_backward(d, &head, &a, &e, &ra, &rl, &mut dh)
        .unwrap();
    check("policy dhead", &dh, &f, &head, 1e-3);
}

/// The reparameterised Gaussian + KL backward against central differences of
/// `L = Σ r ⊙ z + w Σ_rows kl` in μ and log σ²; beyond the ±10 clamp the objective is flat in
/// log σ² and the clamp's mask passes no gradient (a separate check: e^10 in the KL would
/// swamp an f32 difference quotient).
#[test]
fn vae_sample_kl_backward_matches_finite_differences() {
    let b = CpuBackend::new();
    let (rows, dim) = (5, 3);
    let n = rows * dim;
    let mu = uniform(30, n, -1.5, 1.5);
    let lv = uniform(31, n, -2.0, 2.0);
    let eps = uniform(32, n, -2.0, 2.0);
    let r = uniform(33, n, -1.0, 1.0);
    let w = 0.3f32;
    let forward = |mu: &[f32], lv: &[f32]| {
        let (mut z, mut kl) = (vec![0.0; n], vec![0.0; rows]);
        b.vae_sample_kl(rows, dim, &mu.to_vec(), &lv.to_vec(), &eps, &mut z, &mut kl)
            .unwrap();
        (z, kl)
    };
    let f = |mu: &[f32], lv: &[f32]| {
        let (z, kl) = forward(mu, lv);
        project(&r, &z) + w as f64 * kl.iter().map(|&k| k as f64).sum::<f64>()
    };
    let backward = |lv: &[f32]| {
        let (mut dmu, mut dlv) = (vec![0.0; n], vec![0.0; n]);
        b.vae_sample_kl_backward(
            rows,
            dim,
            w,
            &mu,
            &lv.to_vec(),
            &eps,
            &r,
            &mut dmu,
            &mut dlv,
        )
        .unwrap();
        (dmu, dlv)
    };
    let (dmu, dlv) = backward(&lv);
    check("vae dmu", &dmu, &|m| f(m, &lv), &mu, 1e-3);
    check("vae dlog_var", &dlv, &|l| f(&mu, l), &lv, 1e-3);
    // beyond the clamp, on either side
    for (at, beyond) in [(1, 11.0), (7, -10.5)] {
        let mut lv2 = lv.clone();
        lv2[at] = beyond;
        let moved = {
            let mut l = lv2.clone();
            l[at] += 0.5 * beyond.signum();
            l
        };
        assert_eq!(
            forward(&mu, &lv2),
            forward(&mu, &moved),
            "flat beyond the clamp"
        );
        let (dmu2, dlv2) = backward(&lv2);
        assert_eq!(dlv2[at], 0.0, "no gradient beyond the clamp");
        assert_eq!(dmu2[at], r[at] + w * mu[at]);
    }
}

/// The tanh slope's backward: `ā = −2 h ⊙ s̄ ⊙ (1 − h²)` is d/da of `Σ r ⊙ (1 − tanh(a)²)`,
/// and `add_mul(−2, h, s̄)` its gradient in h (the form the penalty uses where h has a second
/// use).
#[test]
fn tanh_slope_backward_matches_finite_differences() {
    let b = CpuBackend::new();
    let n = 11;
    let a = uniform(34, n, -2.0, 2.0);
    let r = uniform(35, n, -1.0, 1.0);
    let slope = |h: &[f32]| {
        let mut s = vec![0.0; n];
        b.tanh_slope(n, &h.to_vec(), &mut s).unwrap();
        project(&r, &s)
    };
    let tanh = |a: &[f32]| a.iter().map(|x| x.tanh()).collect::<Vec<f32>>();
    let h = tanh(&a);
    let mut abar = vec![0.0; n];
    b.tanh_slope_backward(n, &h, &r, &mut abar).unwrap();
    check("tanh slope da", &abar, &|a| slope(&tanh(a)), &a, 1e-3);
    let mut hbar = vec![0.0; n];
    b.add_mul(n, -2.0, &h, &r, &mut hbar).unwrap();
    check("tanh slope dh", &hbar, &slope, &h, 1e-3);
}

/// The penalty's outer piece: `ḡ = weight · ∂P/∂g` of `P = mean (‖g_i‖ − 1)²` against central
/// differences of P, rows with ‖g‖ on both sides of 1; a zero row (not differentiable) gets 0.
#[test]
fn penalty_outer_matches_finite_differences() {
    let b = CpuBackend::new();
    let (rows, dim) = (6, 3);
    let mut g = uniform(36, rows * dim, -1.0, 1.0);
    g[3 * dim..4 * dim].fill(0.0);
    let p = |g: &[f32]| {
        let (mut gbar, mut l) = (vec![0.0; g.len()], vec![0.0]);
        b.penalty_outer(rows, dim, 1.0, &g.to_vec(), &mut gbar, &mut l, 0)
            .unwrap();
        l[0] as f64
    };
    let weight = 2.0;
    let (mut gbar, mut l) = (vec![0.0; g.len()], vec![0.0]);
    b.penalty_outer(rows, dim, weight, &g, &mut gbar, &mut l, 0)
        .unwrap();
    let norms: Vec<f32> = g
        .chunks(dim)
        .map(|r| r.iter().map(|x| x * x).sum::<f32>().sqrt())
        .collect();
    assert!(norms.iter().any(|&n| n > 1.0) && norms.iter().any(|&n| n > 0.0 && n < 1.0));
    let idx: Vec<usize> = (0..g.len()).filter(|&i| i / dim != 3).collect();
    let num: Vec<f64> = numeric(&p, &g, &idx, 1e-3)
        .iter()
        .map(|d| weight as f64 * d)
        .collect();
    let got: Vec<f32> = idx.iter().map(|&i| gbar[i]).collect();
    assert_close("penalty dg", &got, &num, TOL_FD);
    assert_eq!(&gbar[3 * dim..4 * dim], [0.0; 3], "a zero row");
}

/// SAC's loss pieces: `dq` of the critics' loss and `dq`, `dlogp` of the actor loss, against
/// finite differences of the per-agent losses they report (summed over agents). The twin
/// critics differ by ≥ 0.5 per row, so the minimum's kink is never within a step.
#[test]
fn sac_loss_gradients_match_finite_differences() {
    let b = CpuBackend::new();
    let d = PolicyDims {
        models: 2,
        batch: 5,
        act_dim: 1,
    };
    let n = d.models * d.batch;
    let q0 = uniform(31, n, -2.0, 2.0);
    let gap = uniform(32, n, 0.5, 1.0);
    let mut q = q0.clone();
    q.extend(q0.iter().zip(&gap).enumerate().map(
        |(i, (&x, &g))| {
            if i % 2 == 0 {
                x + g
            } else {
                x - g
            }
        },
    ));
    let y = uniform(33, n, -2.0, 2.0);
    let logp = uniform(34, n, -3.0, 1.0);
    let alpha = vec![0.2f32, 0.05];
    let critic = |q: &[f32]| {
        let (mut dq, mut l, mut qm) = (vec![0.0; 2 * n], vec![0.0; 2], vec![0.0; 2]);
        b.sac_critic_grad(d, &q.to_vec(), &y, &mut dq, &mut l, &mut qm)
            .unwrap();
        (dq, l.iter().map(|&x| x as f64).sum::<f64>())
    };
    check("sac critic dq", &critic(&q).0, &|qv| critic(qv).1, &q, 1e-2);
    let actor = |q: &[f32], logp: &[f32]| {
        let (mut dq, mut dl, mut l) = (vec![0.0; 2 * n], vec![0.0; n], vec![0.0; 2]);
        b.sac_actor_grad(
            d,
            &q.to_vec(),
            &logp.to_vec(),
            &alpha,
            &mut dq,
            &mut dl,
            &mut l,
        )
        .unwrap();
        (dq, dl, l.iter().map(|&x| x as f64).sum::<f64>())
    };
    let (dq, dlogp, _) = actor(&q, &logp);
    check("sac actor dq", &dq, &|qv| actor(qv, &logp).2, &q, 1e-2);
    check(
        "sac actor dlogp",
        &dlogp,
        &|lv| actor(&q, lv).2,
        &logp,
        1e-2,
    );
}
