// sac.wgsl: SAC's per-update pieces between its GEMMs (src/algo/sac/update.rs), so that an
// update of M agents is recorded into one command buffer with no readback: alpha = exp(log
// alpha), the soft TD target, the critics' and the actor's loss gradients with their per-agent
// losses, the entropy coefficient's Adam step, the twin critics' action gradients summed.
// The CPU reference, op for op: src/engine/cpu/sac.rs. M agents x B transitions; the twin
// critics are (2M, B): critic 0 of every agent, then critic 1.
// One binding layout for all: five read-only inputs, three read-write outputs; each entry says
// which it uses (the others are bound to dummies). Elementwise entries: one thread per
// element; per-agent entries: one workgroup of 256 threads per agent (a strided partial sum
// per thread, then a tree in workgroup memory).

struct Sac {
    models: u32, batch: u32, n: u32, step: u32,
    gamma: f32, lr: f32, target_entropy: f32, _p0: f32,
}

@group(0) @binding(0) var<uniform> P: Sac;
@group(0) @binding(1) var<storage, read> in0: array<f32>;
@group(0) @binding(2) var<storage, read> in1: array<f32>;
@group(0) @binding(3) var<storage, read> in2: array<f32>;
@group(0) @binding(4) var<storage, read> in3: array<f32>;
@group(0) @binding(5) var<storage, read> in4: array<f32>;
@group(0) @binding(6) var<storage, read_write> out0: array<f32>;
@group(0) @binding(7) var<storage, read_write> out1: array<f32>;
@group(0) @binding(8) var<storage, read_write> out2: array<f32>;

var<workgroup> part0: array<f32, 256>;
var<workgroup> part1: array<f32, 256>;

fn flat_id(wg: vec3<u32>, nwg: vec3<u32>, li: u32) -> u32 {
    return (wg.y * nwg.x + wg.x) * 256u + li;
}

// Sums part0 and part1 over the workgroup into element 0 of each.
fn tree_sum(li: u32) {
    for (var s = 128u; s > 0u; s = s >> 1u) {
        workgroupBarrier();
        if (li < s) {
            part0[li] = part0[li] + part0[li + s];
            part1[li] = part1[li] + part1[li + s];
        }
    }
    workgroupBarrier();
}

// in0 = x (n,); out0 = exp(x).
@compute @workgroup_size(256)
fn exp_elems(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let i = flat_id(wg, nwg, li);
    if (i >= P.n) {
        return;
    }
    out0[i] = exp(in0[i]);
}

// in0 = q_next (2M, B), in1 = logp_next (M, B), in2 = alpha (M,), in3 = rewards (M, B),
// in4 = not_done (M, B); out0 = y = r + not_done gamma (min(Q'_0, Q'_1) - alpha logp).
@compute @workgroup_size(256)
fn sac_td_target(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let i = flat_id(wg, nwg, li);
    let n = P.models * P.batch;
    if (i >= n) {
        return;
    }
    let soft = min(in0[i], in0[n + i]) - in2[i / P.batch] * in1[i];
    out0[i] = in3[i] + in4[i] * P.gamma * soft;
}

// Workgroup m = agent. in0 = q (2M, B), in1 = y (M, B); out0 = dq = (Q_j - y) / B (2M, B),
// out1[m] = critic loss 1/2 sum_j mean_b (Q_j - y)^2, out2[m] = mean_b Q_0.
@compute @workgroup_size(256)
fn sac_critic_grad(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let m = wg.x;
    let n = P.models * P.batch;
    let bs = f32(P.batch);
    var loss = 0.0;
    var qsum = 0.0;
    for (var b = li; b < P.batch; b = b + 256u) {
        let i = m * P.batch + b;
        let e0 = in0[i] - in1[i];
        let e1 = in0[n + i] - in1[i];
        out0[i] = e0 / bs;
        out0[n + i] = e1 / bs;
        loss = loss + 0.5 * e0 * e0 / bs + 0.5 * e1 * e1 / bs;
        qsum = qsum + in0[i] / bs;
    }
    part0[li] = loss;
    part1[li] = qsum;
    tree_sum(li);
    if (li == 0u) {
        out1[m] = part0[0];
        out2[m] = part1[0];
    }
}

// Workgroup m = agent. in0 = q_pi (2M, B), in1 = logp_pi (M, B), in2 = alpha (M,);
// out0 = dq (2M, B): -1/B on the smaller critic (ties: Q_0), 0 on the other;
// out1 = dlogp = alpha / B (M, B); out2[m] = actor loss mean_b (alpha logp - min_j Q_j).
@compute @workgroup_size(256)
fn sac_actor_grad(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let m = wg.x;
    let n = P.models * P.batch;
    let bs = f32(P.batch);
    let a = in2[m];
    var loss = 0.0;
    for (var b = li; b < P.batch; b = b + 256u) {
        let i = m * P.batch + b;
        let q0 = in0[i];
        let q1 = in0[n + i];
        if (q0 <= q1) {
            out0[i] = -1.0 / bs;
            out0[n + i] = 0.0;
        } else {
            out0[i] = 0.0;
            out0[n + i] = -1.0 / bs;
        }
        out1[i] = a / bs;
        loss = loss + (a * in1[i] - min(q0, q1)) / bs;
    }
    part0[li] = loss;
    part1[li] = 0.0;
    tree_sum(li);
    if (li == 0u) {
        out2[m] = part0[0];
    }
}

// Workgroup m = agent. in0 = logp_pi (M, B); out0 = log_alpha (M,), out1 = Adam moments
// [m (M,) | v (M,)], out2[m] = alpha loss -log alpha (mean logp + target_entropy) (before
// the step). g = -(mean logp + target_entropy); Adam (0.9, 0.999, 1e-8) at step P.step.
@compute @workgroup_size(256)
fn entropy_coef_step(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let m = wg.x;
    var sum = 0.0;
    for (var b = li; b < P.batch; b = b + 256u) {
        sum = sum + in0[m * P.batch + b];
    }
    part0[li] = sum;
    part1[li] = 0.0;
    tree_sum(li);
    if (li == 0u) {
        let mean_lp = part0[0] / f32(P.batch);
        let g = -(mean_lp + P.target_entropy);
        out2[m] = -out0[m] * (mean_lp + P.target_entropy);
        let t = f32(P.step);
        let c1 = 1.0 - pow(0.9, t);
        let c2 = 1.0 - pow(0.999, t);
        let mo = 0.9 * out1[m] + 0.1 * g;
        let vo = 0.999 * out1[P.models + m] + 0.001 * g * g;
        out1[m] = mo;
        out1[P.models + m] = vo;
        out0[m] = out0[m] - P.lr * (mo / c1) / (sqrt(vo / c2) + 1e-8);
    }
}

// in0 = x (2n,); out0 = x[i] + x[n + i] (n,).
@compute @workgroup_size(256)
fn add_halves(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let i = flat_id(wg, nwg, li);
    if (i >= P.n) {
        return;
    }
    out0[i] = in0[i] + in0[P.n + i];
}
