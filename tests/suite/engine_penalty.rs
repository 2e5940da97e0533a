//! The WGAN-GP gradient penalty's exact double backprop ([`GradPenalty`]): against central
//! differences of every parameter, for a plain tanh critic (TraIRL's D(z)), a deeper one, and
//! a gathered first layer with a trunk behind it (C-AIRL's g(s; c)); and the same numbers on
//! the software adapter.

use contrairl_gpu::engine::nn::{GradPenalty, MlpSpec, PenaltyNet};
use contrairl_gpu::engine::testing::{assert_close, software_or_skip, uniform, Tol, TOL_ELEM};
use contrairl_gpu::engine::{Act, Backend, CpuBackend, GatherDims};

/// Central differences of f32 losses with step 1e-2 (second derivatives of tanh nets in the
/// penalty make the truncation error larger than for a plain backward).
const TOL_FD: Tol = Tol {
    rel: 3e-2,
    abs: 3e-3,
};

/// The same penalty on two backends (f32, different summation orders).
const TOL_BACKENDS: Tol = Tol {
    rel: 2e-3,
    abs: 1e-5,
};

fn tanh_spec(sizes: &[usize]) -> MlpSpec {
    MlpSpec {
        models: 1,
        sizes: sizes.to_vec(),
        hidden: Act::Tanh,
        output: Act::Identity,
    }
}

/// Central differences of `p(params)` for every parameter (each restored exactly: x + h −
/// 2h + h need not round back to x).
fn central(params: &mut [f32], p: &mut dyn FnMut(&[f32]) -> f32) -> Vec<f64> {
    let h = 1e-2f32;
    (0..params.len())
        .map(|j| {
            let orig = params[j];
            params[j] = orig + h;
            let up = p(params) as f64;
            params[j] = orig - h;
            let down = p(params) as f64;
            params[j] = orig;
            (up - down) / (2.0 * h as f64)
        })
        .collect()
}

/// A plain tanh critic of `sizes`: dP/dparams against central differences, the output bias
/// outside the input gradient, a weight that scales the gradient only.
fn check_plain(sizes: &[usize]) {
    let cpu = CpuBackend::new();
    let spec = tanh_spec(sizes);
    // larger weights than the default init, so that ‖g‖ is on both sides of 1
    let mut params: Vec<f32> = spec.init_params(3).iter().map(|w| 2.5 * w).collect();
    let n = 11;
    let z = uniform(4, n * sizes[0], -1.5, 1.5);
    let mut gp = GradPenalty::new(&cpu, &spec, n).unwrap();
    let p = gp
        .penalty(&cpu, PenaltyNet::plain(&params), &z, Some(1.0))
        .unwrap();
    assert!(p > 0.0);
    let grads = gp.grads.clone();
    let want = central(&mut params, &mut |w| {
        let w = w.to_vec();
        gp.penalty(&cpu, PenaltyNet::plain(&w), &z, None).unwrap()
    });
    assert_close(&format!("dP/dparams of {sizes:?}"), &grads, &want, TOL_FD);
    assert!(want.iter().filter(|w| w.abs() > 1e-3).count() > params.len() / 2);
    assert_eq!(*grads.last().unwrap(), 0.0);
    let p2 = gp
        .penalty(&cpu, PenaltyNet::plain(&params), &z, Some(10.0))
        .unwrap();
    assert_eq!(p, p2);
    let tenfold: Vec<f64> = grads.iter().map(|&g| 10.0 * g as f64).collect();
    assert_close("weighted", &gp.grads, &tenfold, TOL_ELEM);
}

#[test]
fn plain_critic_double_backprop_matches_finite_differences() {
    check_plain(&[3, 7, 6, 1]);
}

#[test]
fn deeper_and_shallower_critics_match_finite_differences() {
    check_plain(&[3, 6, 5, 4, 1]);
    check_plain(&[4, 5, 1]);
}

const GROUPS: usize = 3;
const N: usize = 10;

/// C-AIRL's shape: a tanh gathered layer 4 → 6 over 3 groups, a trunk 6 → 5 → 5 → 1.
fn gathered_case() -> (GatherDims, MlpSpec, Vec<f32>, Vec<f32>, Vec<f32>, Vec<u32>) {
    let dims = GatherDims {
        groups: GROUPS,
        batch: N,
        inp: 4,
        out: 6,
    };
    let trunk = tanh_spec(&[6, 5, 5, 1]);
    let table = uniform(7, GROUPS * dims.row_len(), -1.2, 1.2);
    let params: Vec<f32> = trunk.init_params(8).iter().map(|w| 2.5 * w).collect();
    let x = uniform(9, N * dims.inp, -1.5, 1.5);
    let groups: Vec<u32> = (0..N).map(|i| (i * 7 % GROUPS) as u32).collect();
    (dims, trunk, table, params, x, groups)
}

/// P and λ ∂P/∂(trunk, table) of the gathered case on `b`.
fn gathered_on<B: Backend>(
    b: &B,
    table: &[f32],
    params: &[f32],
    weight: Option<f32>,
) -> (f32, Vec<f32>, Vec<f32>) {
    let (dims, trunk, _, _, x, groups) = gathered_case();
    let mut gp = GradPenalty::gathered(b, dims, &trunk, N).unwrap();
    let (t, p, xb, g) = (
        b.upload(table).unwrap(),
        b.upload(params).unwrap(),
        b.upload(&x).unwrap(),
        b.upload_u32(&groups).unwrap(),
    );
    let net = PenaltyNet {
        params: &p,
        gathered: Some((&t, &g)),
    };
    let pen = gp.penalty(b, net, &xb, weight).unwrap();
    let dtable = gp.dtable.as_ref().expect("a gathered penalty has dtable");
    (pen, b.read(&gp.grads).unwrap(), b.read(dtable).unwrap())
}

#[test]
fn gathered_first_layer_double_backprop_matches_finite_differences() {
    let cpu = CpuBackend::new();
    let (dims, _, mut table, mut params, _, _) = gathered_case();
    let (p, grads, dtable) = gathered_on(&cpu, &table, &params, Some(1.0));
    assert!(p > 0.0);
    let t0 = table.clone();
    let want_trunk = central(&mut params, &mut |w| gathered_on(&cpu, &t0, w, None).0);
    assert_close("dP/dtrunk", &grads, &want_trunk, TOL_FD);
    let p0 = params.clone();
    let want_table = central(&mut table, &mut |t| gathered_on(&cpu, t, &p0, None).0);
    assert_close("dP/dtable", &dtable, &want_table, TOL_FD);
    assert!(want_table.iter().filter(|w| w.abs() > 1e-3).count() > table.len() / 2);
    // the output bias is outside ∇ₓD
    assert_eq!(*grads.last().unwrap(), 0.0);
    assert_eq!(dtable.len(), GROUPS * dims.row_len());
}

#[test]
fn gathered_penalty_matches_between_backends() {
    let Some(gpu) = software_or_skip() else {
        return;
    };
    let cpu = CpuBackend::new();
    let (_, _, table, params, _, _) = gathered_case();
    let (pc, gc, tc) = gathered_on(&cpu, &table, &params, Some(2.0));
    let (pg, gg, tg) = gathered_on(&gpu, &table, &params, Some(2.0));
    assert_close("P", &[pg], &[pc as f64], TOL_BACKENDS);
    let f64s = |v: &[f32]| v.iter().map(|&x| x as f64).collect::<Vec<_>>();
    assert_close("dP/dtrunk", &gg, &f64s(&gc), TOL_BACKENDS);
    assert_close("dP/dtable", &tg, &f64s(&tc), TOL_BACKENDS);
}
