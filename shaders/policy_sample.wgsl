// policy_sample.wgsl: tanh-squashed Gaussian policy head (SB3 SquashedDiagGaussian), one
// thread per (model, sample) row. Prepended with rng.wgsl at build time.
// log_std = clamp(raw, -20, 2); u = mean + exp(log_std) eps; a = tanh(u);
// log pi = sum_k [-eps_k^2/2 - log_std_k - ln(2 pi)/2 - ln(1 - a_k^2 + 1e-6)], with
// 1 - a^2 = sech^2(u) = 4t/(1+t)^2, t = exp(-2|u|) (well conditioned as a -> +-1).

struct Policy {
    rows: u32, act_dim: u32, batch: u32, counter: u32,
    deterministic: u32, _p0: u32, _p1: u32, _p2: u32,
}

@group(0) @binding(0) var<uniform> P: Policy;
@group(0) @binding(1) var<storage, read> head: array<f32>;
@group(0) @binding(2) var<storage, read_write> actions: array<f32>;
@group(0) @binding(3) var<storage, read_write> noise: array<f32>;
@group(0) @binding(4) var<storage, read_write> log_prob: array<f32>;
// (M,): model m = row / batch draws normal(seeds[m], counter, (row mod batch) A + k)
@group(0) @binding(5) var<storage, read> seeds: array<u32>;

// 0 past |u| = 20 (SECH2_ZERO_BEYOND in src/engine/cpu/policy.rs): below f32 resolution
// next to the 1e-6 of log(1 - a^2 + 1e-6).
fn sech2(u: f32) -> f32 {
    if (abs(u) > 20.0) {
        return 0.0;
    }
    let t = exp(-2.0 * abs(u));
    return 4.0 * t / ((1.0 + t) * (1.0 + t));
}

@compute @workgroup_size(256)
fn policy_sample(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let r = (wg.y * nwg.x + wg.x) * 256u + li;
    if (r >= P.rows) {
        return;
    }
    let a = P.act_dim;
    var lp = 0.0;
    for (var k = 0u; k < a; k = k + 1u) {
        let idx = r * a + k;
        let ls = clamp(head[r * 2u * a + a + k], -20.0, 2.0);
        var eps = 0.0;
        if (P.deterministic == 0u) {
            eps = normal(seeds[r / P.batch], P.counter, idx % (P.batch * a));
        }
        let u = head[r * 2u * a + k] + exp(ls) * eps;
        actions[idx] = tanh(clamp(u, -15.0, 15.0));
        noise[idx] = eps;
        lp = lp - 0.5 * eps * eps - ls - 0.9189385332046727 - log(sech2(u) + 1e-6);
    }
    log_prob[r] = lp;
}
