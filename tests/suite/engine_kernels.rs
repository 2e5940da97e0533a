//! Every kernel of every backend against the naive f64 references of `engine::testing`, on
//! shapes that break tiling (1, primes, not multiples of the workgroup size). One test body
//! per kernel, stamped out per backend by `backend_tests!`; the `software` instance runs the
//! WGSL kernels on Mesa lavapipe (set `CONTRAIRL_SKIP_GPU_TESTS=1` where none is installed).

use contrairl_gpu::engine::testing::*;
use contrairl_gpu::engine::{
    rng, Act, AdamStep, Backend, CpuBackend, CrossSpec, EngineError, GatherDims, LinearDims,
    PairwiseSpec, ParamAt, PolicyDims, PolicyDraw,
};

const ACTS: [Act; 3] = [Act::Identity, Act::Relu, Act::Tanh];

fn linear_matches_reference<B: Backend>(b: &B) {
    let shapes = [
        LinearDims {
            models: 1,
            batch: 1,
            inp: 1,
            out: 1,
        },
        LinearDims {
            models: 2,
            batch: 67,
            inp: 13,
            out: 70,
        },
        LinearDims {
            models: 3,
            batch: 129,
            inp: 65,
            out: 3,
        },
        LinearDims {
            models: 1,
            batch: 5,
            inp: 131,
            out: 17,
        },
        // exact multiples of the 64×64 tile, many depth tiles (SAC's hidden layer shape)
        LinearDims {
            models: 2,
            batch: 128,
            inp: 256,
            out: 64,
        },
    ];
    for (s, d) in shapes.into_iter().enumerate() {
        for act in ACTS {
            let seed = 10 * s as u64;
            // params: some padding, then bias, then weights (any layout must work)
            let at = ParamAt {
                w: 3 + d.b_len(),
                b: 3,
            };
            let plen = at.w + d.w_len() + 2;
            let p = uniform(seed, plen, -0.5, 0.5);
            let x = uniform(seed + 1, d.x_len(), -1.0, 1.0);
            let dyv = uniform(seed + 2, d.y_len(), -1.0, 1.0);
            let y_ref = ref_linear_forward(d, act, &x, &p, at);
            let (dw, db, dx_ref) = ref_linear_backward(d, act, &x, &p, at, &y_ref, &dyv);

            let (xb, pb) = (b.upload(&x).unwrap(), b.upload(&p).unwrap());
            let mut y = b.zeros(d.y_len()).unwrap();
            b.linear_forward(d, act, &xb, &pb, at, &mut y).unwrap();
            let what = format!("{} {act:?}", d.describe());
            assert_close(&format!("y {what}"), &b.read(&y).unwrap(), &y_ref, TOL_GEMM);

            let mut dy = b.upload(&dyv).unwrap();
            let mut g = b.upload(&vec![7.0; plen]).unwrap();
            let mut dx = b.zeros(d.x_len()).unwrap();
            b.linear_backward(
                d,
                act,
                &xb,
                &pb,
                at,
                &y,
                &mut dy,
                Some(&mut g),
                Some(&mut dx),
            )
            .unwrap();
            let gv = b.read(&g).unwrap();
            assert_close(
                &format!("dW {what}"),
                &gv[at.w..at.w + d.w_len()],
                &dw,
                TOL_GEMM,
            );
            assert_close(
                &format!("db {what}"),
                &gv[at.b..at.b + d.b_len()],
                &db,
                TOL_GEMM,
            );
            assert_eq!(gv[0], 7.0, "grads outside the layer must be untouched");
            assert_eq!(
                gv[plen - 1],
                7.0,
                "grads outside the layer must be untouched"
            );
            assert_close(
                &format!("dx {what}"),
                &b.read(&dx).unwrap(),
                &dx_ref,
                TOL_GEMM,
            );
            // without weight gradients: the same dx, nothing written to any grads buffer
            let mut dy = b.upload(&dyv).unwrap();
            let mut dx = b.zeros(d.x_len()).unwrap();
            b.linear_backward(d, act, &xb, &pb, at, &y, &mut dy, None, Some(&mut dx))
                .unwrap();
            assert_close(
                &format!("dx without weight grads {what}"),
                &b.read(&dx).unwrap(),
                &dx_ref,
                TOL_GEMM,
            );
        }
    }
}

fn gather_matches_reference<B: Backend>(b: &B) {
    for (s, d) in [
        GatherDims {
            groups: 1,
            batch: 1,
            inp: 1,
            out: 1,
        },
        GatherDims {
            groups: 5,
            batch: 263,
            inp: 17,
            out: 32,
        },
        GatherDims {
            groups: 3,
            batch: 70,
            inp: 7,
            out: 8,
        },
    ]
    .into_iter()
    .enumerate()
    {
        for act in ACTS {
            let seed = 100 + s as u64;
            let x = uniform(seed, d.batch * d.inp, -1.0, 1.0);
            let ids = ints(seed + 1, d.batch, d.groups as u32);
            let t = uniform(seed + 2, d.groups * d.row_len(), -0.5, 0.5);
            let dyv = uniform(seed + 3, d.batch * d.out, -1.0, 1.0);
            let y_ref = ref_gather_forward(d, act, &x, &ids, &t);
            let (dt_ref, dx_ref) = ref_gather_backward(d, act, &x, &ids, &t, &y_ref, &dyv);
            let (xb, ib, tb) = (
                b.upload(&x).unwrap(),
                b.upload_u32(&ids).unwrap(),
                b.upload(&t).unwrap(),
            );
            let mut y = b.zeros(d.batch * d.out).unwrap();
            b.gather_linear_forward(d, act, &xb, &ib, &tb, &mut y)
                .unwrap();
            let what = format!("{} {act:?}", d.describe());
            assert_close(&format!("y {what}"), &b.read(&y).unwrap(), &y_ref, TOL_GEMM);
            let mut dy = b.upload(&dyv).unwrap();
            let mut dt = b.zeros(t.len()).unwrap();
            let mut dx = b.zeros(x.len()).unwrap();
            b.gather_linear_backward(d, act, &xb, &ib, &tb, &y, &mut dy, &mut dt, Some(&mut dx))
                .unwrap();
            assert_close(
                &format!("dtable {what}"),
                &b.read(&dt).unwrap(),
                &dt_ref,
                TOL_GEMM,
            );
            assert_close(
                &format!("dx {what}"),
                &b.read(&dx).unwrap(),
                &dx_ref,
                TOL_GEMM,
            );
        }
    }
}

fn norm_and_cosine_match_reference<B: Backend>(b: &B) {
    for (rows, dim) in [(1, 1), (257, 4), (300, 2), (3, 8)] {
        let z = uniform(rows as u64, rows * dim, -2.0, 2.0);
        let z2 = uniform(rows as u64 + 9, rows * dim, -2.0, 2.0);
        let du = uniform(rows as u64 + 1, rows * dim, -1.0, 1.0);
        let mut u_ref = vec![0.0f64; rows * dim];
        let mut n_ref = vec![0.0f64; rows];
        let mut dz_ref = vec![0.0f64; rows * dim];
        for r in 0..rows {
            let zr: Vec<f64> = z[r * dim..(r + 1) * dim]
                .iter()
                .map(|&v| v as f64)
                .collect();
            let n = zr.iter().map(|v| v * v).sum::<f64>().sqrt();
            n_ref[r] = n;
            let proj: f64 = (0..dim).map(|k| zr[k] / n * du[r * dim + k] as f64).sum();
            for k in 0..dim {
                u_ref[r * dim + k] = zr[k] / n;
                dz_ref[r * dim + k] = (du[r * dim + k] as f64 - zr[k] / n * proj) / n;
            }
        }
        let zb = b.upload(&z).unwrap();
        let (mut u, mut nb) = (b.zeros(rows * dim).unwrap(), b.zeros(rows).unwrap());
        b.l2_normalize(rows, dim, &zb, &mut u, &mut nb).unwrap();
        assert_close("u", &b.read(&u).unwrap(), &u_ref, TOL_ELEM);
        assert_close("norms", &b.read(&nb).unwrap(), &n_ref, TOL_ELEM);
        let dub = b.upload(&du).unwrap();
        let mut dz = b.zeros(rows * dim).unwrap();
        b.l2_normalize_backward(rows, dim, &u, &nb, &dub, &mut dz)
            .unwrap();
        assert_close("dz", &b.read(&dz).unwrap(), &dz_ref, TOL_GEMM);
        let z2b = b.upload(&z2).unwrap();
        let mut sim = b.zeros(rows).unwrap();
        b.rowwise_dot(rows, dim, &zb, &z2b, &mut sim).unwrap();
        let sim_ref: Vec<f64> = (0..rows)
            .map(|r| {
                (0..dim)
                    .map(|k| z[r * dim + k] as f64 * z2[r * dim + k] as f64)
                    .sum()
            })
            .collect();
        assert_close("rowwise dot", &b.read(&sim).unwrap(), &sim_ref, TOL_GEMM);
        let gout = uniform(rows as u64 + 5, rows, -1.0, 1.0);
        let gb = b.upload(&gout).unwrap();
        let (mut da, mut db) = (b.zeros(rows * dim).unwrap(), b.zeros(rows * dim).unwrap());
        b.rowwise_dot_backward(rows, dim, &zb, &z2b, &gb, &mut da, &mut db)
            .unwrap();
        let da_ref: Vec<f64> = (0..rows * dim)
            .map(|i| gout[i / dim] as f64 * z2[i] as f64)
            .collect();
        let db_ref: Vec<f64> = (0..rows * dim)
            .map(|i| gout[i / dim] as f64 * z[i] as f64)
            .collect();
        assert_close("rowwise dot da", &b.read(&da).unwrap(), &da_ref, TOL_ELEM);
        assert_close("rowwise dot db", &b.read(&db).unwrap(), &db_ref, TOL_ELEM);
    }
}

/// Labels with many positives and same-factor negatives: few factors, phases on a grid.
fn pair_inputs(n: usize, d: usize, seed: u64) -> (Vec<f32>, Vec<u32>, Vec<f32>) {
    let u = unit_rows(seed, n, d);
    let factor = ints(seed + 1, n, 3);
    let phase: Vec<f32> = ints(seed + 2, n, 40)
        .iter()
        .map(|&k| k as f32 / 39.0)
        .collect();
    (u, factor, phase)
}

fn check_pairwise<B: Backend>(b: &B, n: usize, d: usize) {
    let spec = PairwiseSpec::paper(n, d);
    let (u, factor, phase) = pair_inputs(n, d, n as u64 * 31 + d as u64);
    let (loss_ref, du_ref) = ref_pairwise(&spec, &u, &factor, &phase);
    let (ub, fb, pb) = (
        b.upload(&u).unwrap(),
        b.upload_u32(&factor).unwrap(),
        b.upload(&phase).unwrap(),
    );
    let mut du = b.zeros(n * d).unwrap();
    let mut loss = b.upload(&[5.0, 5.0, 5.0]).unwrap();
    b.pairwise_margin(&spec, &ub, &fb, &pb, &mut du, &mut loss, 1)
        .unwrap();
    let l = b.read(&loss).unwrap();
    assert_close(
        &format!("pairwise loss N={n} d={d}"),
        &l[1..2],
        &[loss_ref],
        TOL_REDUCE,
    );
    assert_eq!((l[0], l[2]), (5.0, 5.0), "only loss[1] is written");
    // gradient entries are O(1/N): tolerance relative to the largest
    let scale = du_ref.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let tol = Tol {
        rel: 1e-4,
        abs: 1e-5 * scale,
    };
    assert_close(
        &format!("pairwise du N={n} d={d}"),
        &b.read(&du).unwrap(),
        &du_ref,
        tol,
    );
}

fn pairwise_matches_naive<B: Backend>(b: &B) {
    for (n, d) in [
        (2, 1),
        (3, 4),
        (4, 2),
        (5, 5),
        (17, 2),
        (67, 4),
        (130, 3),
        (777, 4),
        (777, 2),
        (65, 8),
    ] {
        check_pairwise(b, n, d);
    }
}

fn cross_matches_naive<B: Backend>(b: &B) {
    for (na, nb, d) in [(1, 1, 2), (65, 130, 4), (200, 7, 2), (70, 1100, 4)] {
        let spec = CrossSpec {
            na,
            nb,
            dim: d,
            margin: 0.5,
        };
        let ua = unit_rows(na as u64 + 3, na, d);
        let ubv = unit_rows(nb as u64 + 7, nb, d);
        let (l_ref, da_ref, db_ref) = ref_cross(&spec, &ua, &ubv);
        let (uab, ubb) = (b.upload(&ua).unwrap(), b.upload(&ubv).unwrap());
        let (mut da, mut db) = (b.zeros(na * d).unwrap(), b.zeros(nb * d).unwrap());
        let mut loss = b.zeros(1).unwrap();
        b.cross_margin(&spec, &uab, &ubb, &mut da, &mut db, &mut loss, 0)
            .unwrap();
        let what = format!("cross {na}x{nb} d={d}");
        assert_close(
            &format!("{what} loss"),
            &b.read(&loss).unwrap(),
            &[l_ref],
            TOL_REDUCE,
        );
        assert_close(
            &format!("{what} dua"),
            &b.read(&da).unwrap(),
            &da_ref,
            TOL_GEMM,
        );
        assert_close(
            &format!("{what} dub"),
            &b.read(&db).unwrap(),
            &db_ref,
            TOL_GEMM,
        );
    }
}

/// Per-model means: `models` blocks of `n` elements, each reduced on its own.
fn losses_match_reference<B: Backend>(b: &B) {
    for (models, n) in [(1usize, 1usize), (1, 70_001), (3, 1000), (2, 257)] {
        let len = models * n;
        let x = uniform(n as u64, len, -30.0, 30.0);
        let y = uniform(n as u64 + 1, len, 0.0, 1.0);
        let (xb, yb) = (b.upload(&x).unwrap(), b.upload(&y).unwrap());
        let mut g = b.zeros(len).unwrap();
        let mut out = b.upload(&vec![9.0; 3 * models + 1]).unwrap();
        let per = |f: &dyn Fn(f64, f64) -> f64| -> Vec<f64> {
            (0..models)
                .map(|m| {
                    (m * n..(m + 1) * n)
                        .map(|i| f(x[i] as f64, y[i] as f64))
                        .sum::<f64>()
                        / n as f64
                })
                .collect()
        };
        let sp = |z: f64| z.max(0.0) + (-z.abs()).exp().ln_1p();
        let mut want = per(&|a, t| (a - t).powi(2));
        want.extend(per(&|z, t| sp(z) - t * z));
        want.extend(per(&|z, _| z));
        want.push(9.0);

        b.mse(models, n, &xb, &yb, &mut g, &mut out, 0).unwrap();
        let dmse: Vec<f64> = x
            .iter()
            .zip(&y)
            .map(|(&a, &t)| 2.0 * (a as f64 - t as f64) / n as f64)
            .collect();
        assert_close("dmse", &b.read(&g).unwrap(), &dmse, TOL_ELEM);
        b.bce_logits(models, n, &xb, &yb, &mut g, &mut out, models)
            .unwrap();
        let dbce: Vec<f64> = x
            .iter()
            .zip(&y)
            .map(|(&z, &t)| (1.0 / (1.0 + (-(z as f64)).exp()) - t as f64) / n as f64)
            .collect();
        assert_close(
            "dbce",
            &b.read(&g).unwrap(),
            &dbce,
            Tol {
                rel: 1e-5,
                abs: 1e-6 / n as f64,
            },
        );
        b.mean(models, n, &xb, &mut out, 2 * models).unwrap();
        let what = format!("mse | bce | mean per model, M={models} n={n}");
        assert_close(
            &what,
            &b.read(&out).unwrap(),
            &want,
            Tol {
                rel: 1e-4,
                abs: 1e-4,
            },
        );
    }
}

fn adam_and_polyak_match_reference<B: Backend>(b: &B) {
    let n = 70_001;
    let p0 = uniform(1, n, -1.0, 1.0);
    let grads: Vec<Vec<f32>> = (0..3).map(|s| uniform(10 + s, n, -1.0, 1.0)).collect();
    let mut pb = b.upload(&p0).unwrap();
    let (mut m, mut v) = (b.zeros(n).unwrap(), b.zeros(n).unwrap());
    let (mut pr, mut mr, mut vr) = (to64(&p0), vec![0.0f64; n], vec![0.0f64; n]);
    for (t, g) in grads.iter().enumerate() {
        let step = AdamStep {
            lr: 1e-3,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            weight_decay: 5e-4,
            t: t as u32 + 1,
        };
        let gb = b.upload(g).unwrap();
        b.adam(&step, &mut pb, &gb, &mut m, &mut v).unwrap();
        let (c1, c2) = (
            1.0 - 0.9f64.powi(t as i32 + 1),
            1.0 - 0.999f64.powi(t as i32 + 1),
        );
        for i in 0..n {
            let gi = g[i] as f64;
            pr[i] -= 1e-3 * 5e-4 * pr[i];
            mr[i] = 0.9 * mr[i] + 0.1 * gi;
            vr[i] = 0.999 * vr[i] + 0.001 * gi * gi;
            pr[i] -= 1e-3 * (mr[i] / c1) / ((vr[i] / c2).sqrt() + 1e-8);
        }
    }
    assert_close("adam params", &b.read(&pb).unwrap(), &pr, TOL_GEMM);
    assert_close("adam m", &b.read(&m).unwrap(), &mr, TOL_GEMM);
    let target0 = uniform(5, n, -1.0, 1.0);
    let mut tb = b.upload(&target0).unwrap();
    b.polyak(0.01, &pb, &mut tb).unwrap();
    let want: Vec<f64> = target0
        .iter()
        .zip(&pr)
        .map(|(&t, &s)| 0.99 * t as f64 + 0.01 * s)
        .collect();
    assert_close("polyak", &b.read(&tb).unwrap(), &want, TOL_GEMM);

    // axpy on a prefix of 70_001 − 37 elements (not a multiple of the 256-wide workgroup):
    // the tail must stay untouched.
    let k = n - 37;
    let mut yb = b.upload(&target0).unwrap();
    b.axpy(k, -0.75, &pb, &mut yb).unwrap();
    let got = b.read(&yb).unwrap();
    let x = b.read(&pb).unwrap();
    let want: Vec<f64> = (0..n)
        .map(|i| {
            let t = target0[i] as f64;
            if i < k {
                t - 0.75 * x[i] as f64
            } else {
                t
            }
        })
        .collect();
    assert_close("axpy", &got, &want, TOL_GEMM);
    let err = b.axpy(n + 1, 1.0, &pb, &mut yb).unwrap_err().to_string();
    assert!(err.contains("axpy"), "{err}");
}

fn policy_matches_reference<B: Backend>(b: &B) {
    let d = PolicyDims {
        models: 3,
        batch: 101,
        act_dim: 6,
    };
    let mut head = uniform(3, d.rows() * 2 * d.act_dim, -3.0, 3.0);
    head[d.act_dim] = -25.0; // log_std below the clamp
    head[d.act_dim + 1] = 4.0; // above
    let draw = PolicyDraw {
        counter: 7,
        deterministic: false,
    };
    // one seed per model: model m's row b draws normal(seeds[m], counter, b·A + k)
    let seeds = [42u32, 7, 0xDEAD_BEEF];
    let seeds_b = b.upload_u32(&seeds).unwrap();
    let a = d.act_dim;
    let (mut act_ref, mut noise_ref, mut lp_ref) = (vec![], vec![], vec![]);
    for r in 0..d.rows() {
        let mut lp = 0.0f64;
        let (m, row) = (r / d.batch, r % d.batch);
        for k in 0..a {
            let eps = rng::normal(seeds[m], draw.counter, (row * a + k) as u32) as f64;
            let ls = (head[r * 2 * a + a + k] as f64).clamp(-20.0, 2.0);
            let u = head[r * 2 * a + k] as f64 + ls.exp() * eps;
            act_ref.push(u.tanh());
            noise_ref.push(eps);
            let sech2 = 1.0 / u.cosh().powi(2);
            lp += -0.5 * eps * eps
                - ls
                - 0.5 * (2.0 * std::f64::consts::PI).ln()
                - (sech2 + 1e-6).ln();
        }
        lp_ref.push(lp);
    }
    let hb = b.upload(&head).unwrap();
    let mut acts = b.zeros(d.rows() * a).unwrap();
    let mut noise = b.zeros(d.rows() * a).unwrap();
    let mut lp = b.zeros(d.rows()).unwrap();
    b.policy_sample(d, draw, &seeds_b, &hb, &mut acts, &mut noise, &mut lp)
        .unwrap();
    assert_close(
        "policy noise",
        &b.read(&noise).unwrap(),
        &noise_ref,
        TOL_RNG,
    );
    let acts_v = b.read(&acts).unwrap();
    assert_close(
        "policy actions",
        &acts_v,
        &act_ref,
        Tol {
            rel: 1e-4,
            abs: 1e-5,
        },
    );
    assert_close(
        "policy log_prob",
        &b.read(&lp).unwrap(),
        &lp_ref,
        Tol {
            rel: 1e-4,
            abs: 1e-4,
        },
    );

    let da = uniform(8, d.rows() * a, -1.0, 1.0);
    let dl = uniform(9, d.rows(), -1.0, 1.0);
    let noise_v = b.read(&noise).unwrap();
    let mut dh_ref = vec![0.0f64; head.len()];
    for r in 0..d.rows() {
        for k in 0..a {
            let i = r * a + k;
            let act = acts_v[i] as f64;
            let raw = head[r * 2 * a + a + k] as f64;
            let u = head[r * 2 * a + k] as f64 + raw.clamp(-20.0, 2.0).exp() * noise_v[i] as f64;
            let om = 1.0 / u.cosh().powi(2);
            let du = da[i] as f64 * om + dl[r] as f64 * 2.0 * act * om / (om + 1e-6);
            dh_ref[r * 2 * a + k] = du;
            dh_ref[r * 2 * a + a + k] = if (-20.0..=2.0).contains(&raw) {
                du * raw.exp() * noise_v[i] as f64 - dl[r] as f64
            } else {
                0.0
            };
        }
    }
    let (dab, dlb) = (b.upload(&da).unwrap(), b.upload(&dl).unwrap());
    let mut dh = b.zeros(head.len()).unwrap();
    b.policy_backward(d, &hb, &acts, &noise, &dab, &dlb, &mut dh)
        .unwrap();
    assert_close(
        "policy dhead",
        &b.read(&dh).unwrap(),
        &dh_ref,
        Tol {
            rel: 1e-4,
            abs: 1e-5,
        },
    );

    let det = PolicyDraw {
        deterministic: true,
        ..draw
    };
    b.policy_sample(d, det, &seeds_b, &hb, &mut acts, &mut noise, &mut lp)
        .unwrap();
    let means: Vec<f64> = (0..d.rows() * a)
        .map(|i| (head[(i / a) * 2 * a + i % a] as f64).tanh())
        .collect();
    assert_close(
        "deterministic actions",
        &b.read(&acts).unwrap(),
        &means,
        Tol {
            rel: 1e-5,
            abs: 1e-6,
        },
    );
}

fn concat_and_split_are_inverse<B: Backend>(b: &B) {
    for (rows, da, db) in [(1, 1, 1), (301, 17, 6), (5, 3, 130)] {
        let a = uniform(rows as u64, rows * da, -1.0, 1.0);
        let c = uniform(rows as u64 + 1, rows * db, -1.0, 1.0);
        let mut want = Vec::new();
        for r in 0..rows {
            want.extend_from_slice(&a[r * da..(r + 1) * da]);
            want.extend_from_slice(&c[r * db..(r + 1) * db]);
        }
        let (ab, cb) = (b.upload(&a).unwrap(), b.upload(&c).unwrap());
        let mut joined = b.zeros(rows * (da + db)).unwrap();
        b.concat_cols(rows, da, db, &ab, &cb, &mut joined).unwrap();
        assert_eq!(
            b.read(&joined).unwrap(),
            want,
            "concat ({rows}, {da} + {db})"
        );
        let (mut ga, mut gc) = (b.zeros(rows * da).unwrap(), b.zeros(rows * db).unwrap());
        b.split_cols(rows, da, db, &joined, &mut ga, &mut gc)
            .unwrap();
        assert_eq!(b.read(&ga).unwrap(), a, "split left ({rows}, {da})");
        assert_eq!(b.read(&gc).unwrap(), c, "split right ({rows}, {db})");
    }
}

fn shape_mismatch_is_a_clear_error<B: Backend>(b: &B) {
    let d = LinearDims {
        models: 2,
        batch: 3,
        inp: 4,
        out: 5,
    };
    let x = b.zeros(23).unwrap();
    let p = b.zeros(100).unwrap();
    let mut y = b.zeros(30).unwrap();
    let err = b
        .linear_forward(d, Act::Relu, &x, &p, ParamAt { w: 0, b: 40 }, &mut y)
        .unwrap_err();
    match &err {
        EngineError::Shape {
            what,
            given,
            expected,
            ..
        } => {
            assert_eq!((*what, *given, *expected), ("x", 23, 24));
        }
        other => panic!("expected a shape error, got {other}"),
    }
    let msg = err.to_string();
    assert!(
        msg.contains("23") && msg.contains("24") && msg.contains("M=2"),
        "{msg}"
    );
    let spec = PairwiseSpec::paper(10, 9);
    let u = b.zeros(90).unwrap();
    let f = b.upload_u32(&[0; 10]).unwrap();
    let ph = b.zeros(10).unwrap();
    let (mut du, mut l) = (b.zeros(90).unwrap(), b.zeros(1).unwrap());
    let err = b
        .pairwise_margin(&spec, &u, &f, &ph, &mut du, &mut l, 0)
        .unwrap_err()
        .to_string();
    assert!(err.contains("latent dim 9"), "{err}");
    let err = b
        .pairwise_margin(&PairwiseSpec::paper(10, 8), &u, &f, &ph, &mut du, &mut l, 1)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("u (N, d)") && err.contains("90") && err.contains("80"),
        "{err}"
    );
}

/// `(rows, dim)` of the baselines' row-wise kernels: one row, a prime, one past a workgroup of
/// 256 threads with a dim that is not a power of two, and past it with dim 1.
const BASELINE_ROWS: [(usize, usize); 4] = [(1, 1), (37, 3), (257, 17), (300, 1)];
/// Lengths of the baselines' elementwise kernels (the last one folds the grid).
const BASELINE_LENS: [usize; 4] = [1, 37, 257, 70_001];

/// The reparameterised Gaussian + KL and its backward, some log σ² beyond the ±10 clamp
/// (no gradient passes there).
fn vae_sample_kl_matches_reference<B: Backend>(b: &B) {
    for (rows, dim) in BASELINE_ROWS {
        let n = rows * dim;
        let seed = 200 + n as u64;
        let mu = uniform(seed, n, -2.0, 2.0);
        let lv = uniform(seed + 1, n, -12.0, 12.0);
        let eps = uniform(seed + 2, n, -2.0, 2.0);
        let dzv = uniform(seed + 3, n, -1.0, 1.0);
        let w_kl = 0.3;
        let what = format!("(rows={rows}, dim={dim})");
        let (z_ref, kl_ref) = ref_vae_sample_kl(dim, &mu, &lv, &eps);
        let (dmu_ref, dlv_ref) = ref_vae_sample_kl_backward(w_kl, &mu, &lv, &eps, &dzv);
        let (mub, lvb, eb, dzb) = (
            b.upload(&mu).unwrap(),
            b.upload(&lv).unwrap(),
            b.upload(&eps).unwrap(),
            b.upload(&dzv).unwrap(),
        );
        let (mut z, mut kl) = (b.zeros(n).unwrap(), b.zeros(rows).unwrap());
        b.vae_sample_kl(rows, dim, &mub, &lvb, &eb, &mut z, &mut kl)
            .unwrap();
        assert_close(&format!("z {what}"), &b.read(&z).unwrap(), &z_ref, TOL_ELEM);
        // a sum of `dim` terms per row
        assert_close(
            &format!("kl {what}"),
            &b.read(&kl).unwrap(),
            &kl_ref,
            TOL_REDUCE,
        );
        let (mut dmu, mut dlv) = (b.zeros(n).unwrap(), b.zeros(n).unwrap());
        b.vae_sample_kl_backward(rows, dim, w_kl, &mub, &lvb, &eb, &dzb, &mut dmu, &mut dlv)
            .unwrap();
        assert_close(
            &format!("dmu {what}"),
            &b.read(&dmu).unwrap(),
            &dmu_ref,
            TOL_ELEM,
        );
        let dlv = b.read(&dlv).unwrap();
        assert_close(&format!("dlog_var {what}"), &dlv, &dlv_ref, TOL_ELEM);
        for (j, &x) in lv.iter().enumerate() {
            if x.abs() >= 10.0 {
                assert_eq!(dlv[j], 0.0, "dlog_var {what} at {j}: beyond the clamp");
            }
        }
    }
    // a wrong length names the buffer
    let x = b.zeros(6).unwrap();
    let (mut z, mut kl) = (b.zeros(6).unwrap(), b.zeros(3).unwrap());
    let err = b
        .vae_sample_kl(2, 3, &x, &x, &x, &mut z, &mut kl)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("kl") && err.contains('3') && err.contains('2'),
        "{err}"
    );
}

/// The reward clamp with its mask, and the gradient penalty's elementwise pieces.
fn clamp_and_penalty_pieces_match_reference<B: Backend>(b: &B) {
    for n in BASELINE_LENS {
        let seed = 300 + n as u64;
        let x = uniform(seed, n, -3.0, 3.0);
        let h = uniform(seed + 1, n, -1.0, 1.0);
        let r = uniform(seed + 2, n, -2.0, 2.0);
        let y0 = uniform(seed + 3, n, -1.0, 1.0);
        let what = format!("(n={n})");
        let bound = 1.5;
        let mut xb = b.upload(&x).unwrap();
        let mut mask = b.upload(&vec![7.0; n]).unwrap();
        b.clamp_with_mask(n, bound, &mut xb, &mut mask).unwrap();
        let clamped: Vec<f32> = x.iter().map(|v| v.clamp(-bound, bound)).collect();
        let inside: Vec<f32> = x
            .iter()
            .map(|v| f32::from(u8::from(v.abs() < bound)))
            .collect();
        assert_eq!(b.read(&xb).unwrap(), clamped, "clamped {what}");
        assert_eq!(b.read(&mask).unwrap(), inside, "mask {what}");

        let (hb, rb) = (b.upload(&h).unwrap(), b.upload(&r).unwrap());
        let mut out = b.zeros(n).unwrap();
        b.tanh_slope(n, &hb, &mut out).unwrap();
        let want: Vec<f64> = h.iter().map(|&v| 1.0 - (v as f64).powi(2)).collect();
        assert_close(
            &format!("tanh slope {what}"),
            &b.read(&out).unwrap(),
            &want,
            TOL_ELEM,
        );
        b.tanh_slope_backward(n, &hb, &rb, &mut out).unwrap();
        let want: Vec<f64> = h
            .iter()
            .zip(&r)
            .map(|(&v, &s)| -2.0 * v as f64 * s as f64 * (1.0 - (v as f64).powi(2)))
            .collect();
        assert_close(
            &format!("tanh slope backward {what}"),
            &b.read(&out).unwrap(),
            &want,
            TOL_ELEM,
        );
        b.mul(n, &hb, &rb, &mut out).unwrap();
        let prod: Vec<f64> = h
            .iter()
            .zip(&r)
            .map(|(&a, &c)| a as f64 * c as f64)
            .collect();
        assert_close(
            &format!("mul {what}"),
            &b.read(&out).unwrap(),
            &prod,
            TOL_ELEM,
        );
        let mut y = b.upload(&y0).unwrap();
        b.add_mul(n, -2.0, &hb, &rb, &mut y).unwrap();
        let want: Vec<f64> = y0
            .iter()
            .zip(&prod)
            .map(|(&a, &p)| a as f64 - 2.0 * p)
            .collect();
        assert_close(
            &format!("add_mul {what}"),
            &b.read(&y).unwrap(),
            &want,
            TOL_ELEM,
        );
        b.scale(n, 0.25, &mut y).unwrap();
        let want: Vec<f64> = want.iter().map(|v| 0.25 * v).collect();
        assert_close(
            &format!("scale {what}"),
            &b.read(&y).unwrap(),
            &want,
            TOL_ELEM,
        );
    }
}

/// The penalty's outer piece `(‖g_i‖ − 1)²` and its gradient, norms on both sides of 1 and a
/// zero row (no gradient), the mean written to one slot of a longer loss buffer.
fn penalty_outer_matches_reference<B: Backend>(b: &B) {
    for (rows, dim) in BASELINE_ROWS {
        let n = rows * dim;
        let mut g = uniform(400 + n as u64, n, -1.2, 1.2);
        if rows > 1 {
            g[dim..2 * dim].fill(0.0);
        }
        let weight = 2.5;
        let (p_ref, gbar_ref) = ref_penalty_outer(dim, weight, &g);
        let gb = b.upload(&g).unwrap();
        let mut gbar = b.upload(&vec![7.0; n]).unwrap();
        let mut loss = b.upload(&[9.0, 9.0, 9.0]).unwrap();
        b.penalty_outer(rows, dim, weight, &gb, &mut gbar, &mut loss, 1)
            .unwrap();
        let what = format!("(rows={rows}, dim={dim})");
        assert_close(
            &format!("gbar {what}"),
            &b.read(&gbar).unwrap(),
            &gbar_ref,
            TOL_GEMM,
        );
        let want = [9.0, p_ref, 9.0];
        assert_close(
            &format!("P {what}"),
            &b.read(&loss).unwrap(),
            &want,
            TOL_REDUCE,
        );
    }
}

/// The penalty's interpolates ẑ, TD3's clipped target noise and SFM's twin-mean TD target.
fn interpolates_noise_and_td_target_match_reference<B: Backend>(b: &B) {
    for (rows, dim) in BASELINE_ROWS {
        let n = rows * dim;
        let seed = 500 + n as u64;
        let alpha = uniform(seed, rows, 0.0, 1.0);
        let (a, c) = (
            uniform(seed + 1, n, -2.0, 2.0),
            uniform(seed + 2, n, -2.0, 2.0),
        );
        let (ab, ub, cb) = (
            b.upload(&alpha).unwrap(),
            b.upload(&a).unwrap(),
            b.upload(&c).unwrap(),
        );
        let mut out = b.zeros(n).unwrap();
        b.lerp_rows(rows, dim, &ab, &ub, &cb, &mut out).unwrap();
        let want: Vec<f64> = (0..n)
            .map(|i| {
                let t = alpha[i / dim] as f64;
                t * a[i] as f64 + (1.0 - t) * c[i] as f64
            })
            .collect();
        let what = format!("(rows={rows}, dim={dim})");
        assert_close(
            &format!("lerp rows {what}"),
            &b.read(&out).unwrap(),
            &want,
            TOL_ELEM,
        );
        // every third row terminated: no bootstrap
        let phi = uniform(seed + 3, n, -1.0, 1.0);
        let discount: Vec<f32> = (0..rows)
            .map(|i| if i % 3 == 1 { 0.0 } else { 0.99 })
            .collect();
        let (pb, db) = (b.upload(&phi).unwrap(), b.upload(&discount).unwrap());
        b.sf_td_target(rows, dim, &pb, &ub, &cb, &db, &mut out)
            .unwrap();
        let want: Vec<f64> = (0..n)
            .map(|i| phi[i] as f64 + discount[i / dim] as f64 * 0.5 * (a[i] as f64 + c[i] as f64))
            .collect();
        assert_close(
            &format!("sf td target {what}"),
            &b.read(&out).unwrap(),
            &want,
            TOL_ELEM,
        );
    }
    for n in BASELINE_LENS {
        let acts = uniform(600 + n as u64, n, -1.0, 1.0);
        let noise = uniform(601 + n as u64, n, -4.0, 4.0);
        let (sigma, clip) = (0.2, 0.5);
        let (ab, nb) = (b.upload(&acts).unwrap(), b.upload(&noise).unwrap());
        let mut out = b.zeros(n).unwrap();
        b.smooth_target_actions(n, sigma, clip, &ab, &nb, &mut out)
            .unwrap();
        let want: Vec<f64> = acts
            .iter()
            .zip(&noise)
            .map(|(&a, &e)| {
                let e = (sigma as f64 * e as f64).clamp(-clip as f64, clip as f64);
                (a as f64 + e).clamp(-1.0, 1.0)
            })
            .collect();
        let got = b.read(&out).unwrap();
        assert_close(&format!("target noise (n={n})"), &got, &want, TOL_ELEM);
        assert!(got.iter().all(|a| a.abs() <= 1.0));
    }
}

/// SAC's per-update pieces (`Backend::sac_*`, `exp`, `entropy_coef_step`, `add_halves`)
/// against f64 loops, at B = 1, a prime and past one workgroup (the per-agent kernels' stride).
fn sac_pieces_match_reference<B: Backend>(b: &B) {
    for (models, batch) in [(1, 1), (3, 37), (2, 300)] {
        let d = PolicyDims {
            models,
            batch,
            act_dim: 1,
        };
        let (n, seed) = (models * batch, 700 + (models * batch) as u64);
        let what = format!("(M={models}, B={batch})");
        let up = |v: &[f32]| b.upload(v).unwrap();
        let f64s = |v: &[f32]| v.iter().map(|&x| x as f64).collect::<Vec<_>>();
        let q = uniform(seed, 2 * n, -3.0, 3.0);
        let logp = uniform(seed + 1, n, -4.0, 2.0);
        let log_alpha = uniform(seed + 2, models, -2.0, 0.5);
        let rewards = uniform(seed + 3, n, -1.0, 1.0);
        let not_done: Vec<f32> = (0..n).map(|i| if i % 5 == 2 { 0.0 } else { 1.0 }).collect();
        let (qb, lpb, lab, rb, ndb) = (
            up(&q),
            up(&logp),
            up(&log_alpha),
            up(&rewards),
            up(&not_done),
        );
        let mut alpha_b = b.zeros(models).unwrap();
        b.exp(models, &lab, &mut alpha_b).unwrap();
        let alpha: Vec<f64> = log_alpha.iter().map(|&l| (l as f64).exp()).collect();
        assert_close(
            &format!("exp {what}"),
            &b.read(&alpha_b).unwrap(),
            &alpha,
            TOL_ELEM,
        );
        let alpha32 = b.read(&alpha_b).unwrap();

        let mut y = b.zeros(n).unwrap();
        b.sac_td_target(d, 0.99, &qb, &lpb, &alpha_b, &rb, &ndb, &mut y)
            .unwrap();
        let want: Vec<f64> = (0..n)
            .map(|i| {
                let soft =
                    (q[i] as f64).min(q[n + i] as f64) - alpha32[i / batch] as f64 * logp[i] as f64;
                rewards[i] as f64 + not_done[i] as f64 * 0.99 * soft
            })
            .collect();
        assert_close(
            &format!("td target {what}"),
            &b.read(&y).unwrap(),
            &want,
            TOL_ELEM,
        );

        let yv = uniform(seed + 4, n, -3.0, 3.0);
        let yb = up(&yv);
        let (mut dq, mut closs, mut qmean) = (
            b.zeros(2 * n).unwrap(),
            b.zeros(models).unwrap(),
            b.zeros(models).unwrap(),
        );
        b.sac_critic_grad(d, &qb, &yb, &mut dq, &mut closs, &mut qmean)
            .unwrap();
        let bs = batch as f64;
        let dq_want: Vec<f64> = (0..2 * n)
            .map(|i| (q[i] as f64 - yv[i % n] as f64) / bs)
            .collect();
        let mut cl_want = vec![0.0f64; models];
        let mut qm_want = vec![0.0f64; models];
        for i in 0..2 * n {
            let e = q[i] as f64 - yv[i % n] as f64;
            cl_want[(i % n) / batch] += 0.5 * e * e / bs;
            if i < n {
                qm_want[i / batch] += q[i] as f64 / bs;
            }
        }
        assert_close(
            &format!("critic dq {what}"),
            &b.read(&dq).unwrap(),
            &dq_want,
            TOL_ELEM,
        );
        assert_close(
            &format!("critic loss {what}"),
            &b.read(&closs).unwrap(),
            &cl_want,
            TOL_REDUCE,
        );
        assert_close(
            &format!("q mean {what}"),
            &b.read(&qmean).unwrap(),
            &qm_want,
            TOL_REDUCE,
        );

        let (mut dlogp, mut aloss) = (b.zeros(n).unwrap(), b.zeros(models).unwrap());
        b.sac_actor_grad(d, &qb, &lpb, &alpha_b, &mut dq, &mut dlogp, &mut aloss)
            .unwrap();
        let mut dq_want = vec![0.0f64; 2 * n];
        let mut al_want = vec![0.0f64; models];
        for i in 0..n {
            let first = q[i] <= q[n + i];
            dq_want[if first { i } else { n + i }] = -1.0 / bs;
            let a = alpha32[i / batch] as f64;
            al_want[i / batch] += (a * logp[i] as f64 - (q[i] as f64).min(q[n + i] as f64)) / bs;
        }
        let dl_want: Vec<f64> = (0..n).map(|i| alpha32[i / batch] as f64 / bs).collect();
        assert_close(
            &format!("actor dq {what}"),
            &b.read(&dq).unwrap(),
            &dq_want,
            TOL_ELEM,
        );
        assert_close(
            &format!("actor dlogp {what}"),
            &b.read(&dlogp).unwrap(),
            &dl_want,
            TOL_ELEM,
        );
        assert_close(
            &format!("actor loss {what}"),
            &b.read(&aloss).unwrap(),
            &al_want,
            TOL_REDUCE,
        );

        // two Adam steps of log α from nonzero moments
        let m0 = uniform(seed + 5, models, -0.5, 0.5);
        let v0: Vec<f32> = uniform(seed + 6, models, 0.01, 0.5);
        let mut adam0 = m0.clone();
        adam0.extend(&v0);
        let (mut la, mut adam, mut loss) = (up(&log_alpha), up(&adam0), b.zeros(models).unwrap());
        let h = -6.0f64;
        let (mut la_w, mut m_w, mut v_w, mut loss_w) =
            (f64s(&log_alpha), f64s(&m0), f64s(&v0), vec![0.0; models]);
        for step in [3u32, 4] {
            b.entropy_coef_step(d, step, 3e-4, h as f32, &lpb, &mut la, &mut adam, &mut loss)
                .unwrap();
            for k in 0..models {
                let mean: f64 = logp[k * batch..(k + 1) * batch]
                    .iter()
                    .map(|&x| x as f64)
                    .sum::<f64>()
                    / bs;
                let g = -(mean + h);
                loss_w[k] = -la_w[k] * (mean + h);
                m_w[k] = 0.9 * m_w[k] + 0.1 * g;
                v_w[k] = 0.999 * v_w[k] + 0.001 * g * g;
                let (c1, c2) = (
                    1.0 - 0.9f64.powi(step as i32),
                    1.0 - 0.999f64.powi(step as i32),
                );
                la_w[k] -= 3e-4 * (m_w[k] / c1) / ((v_w[k] / c2).sqrt() + 1e-8);
            }
        }
        let mut mv_w = m_w.clone();
        mv_w.extend(&v_w);
        assert_close(
            &format!("entropy log alpha {what}"),
            &b.read(&la).unwrap(),
            &la_w,
            TOL_ELEM,
        );
        assert_close(
            &format!("entropy adam {what}"),
            &b.read(&adam).unwrap(),
            &mv_w,
            TOL_REDUCE,
        );
        assert_close(
            &format!("entropy loss {what}"),
            &b.read(&loss).unwrap(),
            &loss_w,
            TOL_REDUCE,
        );

        let mut halves = b.zeros(n).unwrap();
        b.add_halves(n, &qb, &mut halves).unwrap();
        let want: Vec<f64> = (0..n).map(|i| q[i] as f64 + q[n + i] as f64).collect();
        assert_close(
            &format!("add halves {what}"),
            &b.read(&halves).unwrap(),
            &want,
            TOL_ELEM,
        );
    }
    // shapes are checked: a (M, B) buffer where (2M, B) is due
    let d = PolicyDims {
        models: 2,
        batch: 3,
        act_dim: 1,
    };
    let small = b.zeros(6).unwrap();
    let mut out = b.zeros(12).unwrap();
    let (mut l1, mut l2) = (b.zeros(2).unwrap(), b.zeros(2).unwrap());
    let err = b
        .sac_critic_grad(d, &small, &small, &mut out, &mut l1, &mut l2)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("sac_critic_grad") && err.contains("q (2M, B)"),
        "{err}"
    );
}

macro_rules! backend_tests {
    ($name:ident, $make:expr) => {
        mod $name {
            use super::*;

            macro_rules! case {
                ($test:ident, $body:ident) => {
                    #[test]
                    fn $test() {
                        if let Some(b) = $make {
                            $body(&b);
                        }
                    }
                };
            }

            case!(linear, linear_matches_reference);
            case!(gather, gather_matches_reference);
            case!(norm_and_cosine, norm_and_cosine_match_reference);
            case!(pairwise, pairwise_matches_naive);
            case!(cross, cross_matches_naive);
            case!(losses, losses_match_reference);
            case!(adam_polyak, adam_and_polyak_match_reference);
            case!(policy, policy_matches_reference);
            case!(concat_split, concat_and_split_are_inverse);
            case!(shape_errors, shape_mismatch_is_a_clear_error);
            case!(vae_sample_kl, vae_sample_kl_matches_reference);
            case!(
                clamp_and_penalty_pieces,
                clamp_and_penalty_pieces_match_reference
            );
            case!(penalty_outer, penalty_outer_matches_reference);
            case!(sfm_pieces, interpolates_noise_and_td_target_match_reference);
            case!(sac_pieces, sac_pieces_match_reference);
        }
    };
}

backend_tests!(cpu, Some(CpuBackend::new()));
backend_tests!(software, software_or_skip());

/// The full-size batch of the paper (N = 4800) on the CPU backend against the naive loop.
#[test]
fn cpu_pairwise_at_paper_size() {
    check_pairwise(&CpuBackend::new(), 4800, 4);
}

/// The paper's N = 4800 through the WGSL kernel on the software adapter (≈ 1 s on lavapipe).
#[test]
fn software_pairwise_at_paper_size() {
    if let Some(b) = software_or_skip() {
        check_pairwise(&b, 4800, 4);
    }
}
