// policy_backward.wgsl: reparameterised backward of the tanh-squashed Gaussian head.
// With s = sech^2(u) = 1 - a^2 (u recomputed from head and noise, stable form):
// dL/du = dL/da s + dL/dlogpi * 2a s/(s + 1e-6); dL/dmean = dL/du;
// dL/dlog_std = (dL/du * exp(log_std) * eps - dL/dlogpi) inside the clamp, else 0.
// One thread per (row, k).

struct PolicyB {
    rows: u32, act_dim: u32, _p0: u32, _p1: u32,
}

@group(0) @binding(0) var<uniform> P: PolicyB;
@group(0) @binding(1) var<storage, read> head: array<f32>;
@group(0) @binding(2) var<storage, read> actions: array<f32>;
@group(0) @binding(3) var<storage, read> noise: array<f32>;
@group(0) @binding(4) var<storage, read> dactions: array<f32>;
@group(0) @binding(5) var<storage, read> dlog_prob: array<f32>;
@group(0) @binding(6) var<storage, read_write> dhead: array<f32>;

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
fn policy_backward(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let t = (wg.y * nwg.x + wg.x) * 256u + li;
    let a = P.act_dim;
    if (t >= P.rows * a) {
        return;
    }
    let r = t / a;
    let k = t % a;
    let act = actions[t];
    let glp = dlog_prob[r];
    let raw = head[r * 2u * a + a + k];
    let ls = clamp(raw, -20.0, 2.0);
    let s = sech2(head[r * 2u * a + k] + exp(ls) * noise[t]);
    let du = dactions[t] * s + glp * 2.0 * act * s / (s + 1e-6);
    dhead[r * 2u * a + k] = du;
    var gs = 0.0;
    if (raw >= -20.0 && raw <= 2.0) {
        gs = du * exp(ls) * noise[t] - glp;
    }
    dhead[r * 2u * a + a + k] = gs;
}
