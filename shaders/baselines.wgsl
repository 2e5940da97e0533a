// baselines.wgsl: the baselines' elementwise pieces between their GEMMs (docs/methods.md):
// TraIRL's reparameterised Gaussian with its per-row KL and their backward, the
// reward clamp with its gradient mask, the gradient penalty's tanh slope, products,
// outer piece and interpolates, SFM's clipped target-policy noise and twin-mean SF TD
// target. The CPU reference, op for op: src/engine/cpu/baselines.rs.
// One binding layout for all: four read-only inputs, two read-write outputs; each entry says
// which it uses (the others are bound to dummies). One thread per element unless it says
// "per row".

struct Base {
    n: u32, rows: u32, dim: u32, _p0: u32,
    scale: f32, bound: f32, _p1: f32, _p2: f32,
}

@group(0) @binding(0) var<uniform> P: Base;
@group(0) @binding(1) var<storage, read> in0: array<f32>;
@group(0) @binding(2) var<storage, read> in1: array<f32>;
@group(0) @binding(3) var<storage, read> in2: array<f32>;
@group(0) @binding(4) var<storage, read> in3: array<f32>;
@group(0) @binding(5) var<storage, read_write> out0: array<f32>;
@group(0) @binding(6) var<storage, read_write> out1: array<f32>;

fn flat_id(wg: vec3<u32>, nwg: vec3<u32>, li: u32) -> u32 {
    return (wg.y * nwg.x + wg.x) * 256u + li;
}

// Per row r < rows: in0 = mu, in1 = log_var, in2 = eps (rows, dim); out0 = z (rows, dim),
// out1 = kl (rows,). lv = clamp(log_var, +-bound); z = mu + exp(lv / 2) eps;
// kl = 1/2 sum_j (mu^2 + exp(lv) - lv - 1).
@compute @workgroup_size(256)
fn vae_sample_kl(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let r = flat_id(wg, nwg, li);
    if (r >= P.rows) {
        return;
    }
    var kl = 0.0;
    for (var k = 0u; k < P.dim; k = k + 1u) {
        let i = r * P.dim + k;
        let mu = in0[i];
        let lv = clamp(in1[i], -P.bound, P.bound);
        out0[i] = mu + exp(0.5 * lv) * in2[i];
        kl = kl + 0.5 * (mu * mu + exp(lv) - lv - 1.0);
    }
    out1[r] = kl;
}

// i < n: in0 = mu, in1 = log_var, in2 = eps, in3 = dz; out0 = dmu, out1 = dlog_var;
// scale = w_kl, bound = the log-variance clamp (no gradient where it is active).
@compute @workgroup_size(256)
fn vae_sample_kl_backward(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let i = flat_id(wg, nwg, li);
    if (i >= P.n) {
        return;
    }
    let dz = in3[i];
    out0[i] = dz + P.scale * in0[i];
    let lv = in1[i];
    var g = 0.0;
    if (abs(lv) < P.bound) {
        let sigma = exp(0.5 * lv);
        g = dz * 0.5 * sigma * in2[i] + P.scale * 0.5 * (exp(lv) - 1.0);
    }
    out1[i] = g;
}

// i < n: out0 = x (in place) becomes clamp(x, +-bound), out1 = mask 1(|x| < bound).
@compute @workgroup_size(256)
fn clamp_with_mask(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let i = flat_id(wg, nwg, li);
    if (i >= P.n) {
        return;
    }
    let v = out0[i];
    out1[i] = select(0.0, 1.0, abs(v) < P.bound);
    out0[i] = clamp(v, -P.bound, P.bound);
}

// i < n: in0 = h; out0 = s = 1 - h^2.
@compute @workgroup_size(256)
fn tanh_slope(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let i = flat_id(wg, nwg, li);
    if (i >= P.n) {
        return;
    }
    let h = in0[i];
    out0[i] = 1.0 - h * h;
}

// i < n: in0 = h, in1 = s_bar; out0 = a_bar = -2 h s_bar (1 - h^2).
@compute @workgroup_size(256)
fn tanh_slope_backward(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let i = flat_id(wg, nwg, li);
    if (i >= P.n) {
        return;
    }
    let h = in0[i];
    out0[i] = -2.0 * h * in1[i] * (1.0 - h * h);
}

// i < n: out0 = in0 * in1.
@compute @workgroup_size(256)
fn mul(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let i = flat_id(wg, nwg, li);
    if (i >= P.n) {
        return;
    }
    out0[i] = in0[i] * in1[i];
}

// i < n: out0 += (scale in0) in1.
@compute @workgroup_size(256)
fn add_mul(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let i = flat_id(wg, nwg, li);
    if (i >= P.n) {
        return;
    }
    out0[i] = out0[i] + P.scale * in0[i] * in1[i];
}

// i < n: out0 = scale out0 (in place).
@compute @workgroup_size(256)
fn scale(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let i = flat_id(wg, nwg, li);
    if (i >= P.n) {
        return;
    }
    out0[i] = P.scale * out0[i];
}

// Per row r < rows: in0 = g (rows, dim); out0 = gbar = scale 2 (|g_r| - 1) g_r / (|g_r| rows)
// (0 if g_r = 0), out1[r] = (|g_r| - 1)^2 (summed into the loss by reduce.wgsl).
@compute @workgroup_size(256)
fn penalty_outer(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let r = flat_id(wg, nwg, li);
    if (r >= P.rows) {
        return;
    }
    var ss = 0.0;
    for (var k = 0u; k < P.dim; k = k + 1u) {
        let x = in0[r * P.dim + k];
        ss = ss + x * x;
    }
    let norm = sqrt(ss);
    out1[r] = (norm - 1.0) * (norm - 1.0);
    var c = 0.0;
    if (norm > 0.0) {
        c = P.scale * 2.0 * (norm - 1.0) / (norm * f32(P.rows));
    }
    for (var k = 0u; k < P.dim; k = k + 1u) {
        let i = r * P.dim + k;
        out0[i] = c * in0[i];
    }
}

// i < rows * dim: in0 = alpha (rows,), in1 = a, in2 = b (rows, dim);
// out0 = alpha_r a + (1 - alpha_r) b.
@compute @workgroup_size(256)
fn lerp_rows(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let i = flat_id(wg, nwg, li);
    if (i >= P.rows * P.dim) {
        return;
    }
    let t = in0[i / P.dim];
    out0[i] = t * in1[i] + (1.0 - t) * in2[i];
}

// i < n: in0 = actions, in1 = noise; scale = sigma, bound = noise clip;
// out0 = clamp(a + clamp(sigma n, -clip, clip), -1, 1).
@compute @workgroup_size(256)
fn smooth_target_actions(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let i = flat_id(wg, nwg, li);
    if (i >= P.n) {
        return;
    }
    let noise = clamp(P.scale * in1[i], -P.bound, P.bound);
    out0[i] = clamp(in0[i] + noise, -1.0, 1.0);
}

// i < rows * dim: in0 = phi, in1 = next1, in2 = next2 (rows, dim), in3 = discount (rows,);
// out0 = y = phi + discount_r 1/2 (next1 + next2).
@compute @workgroup_size(256)
fn sf_td_target(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let i = flat_id(wg, nwg, li);
    if (i >= P.rows * P.dim) {
        return;
    }
    out0[i] = in0[i] + in3[i / P.dim] * 0.5 * (in1[i] + in2[i]);
}
