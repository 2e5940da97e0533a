// elementwise.wgsl: activation backward, bias gradient (column sums), Polyak averaging,
// axpy, sums of stacked blocks.
// One binding layout for all three: `src` (read) and `dst` (read_write).

struct Elem {
    n: u32, act: u32, rows: u32, cols: u32,
    models: u32, dst_off: u32, tau: f32, _pad: u32,
}

@group(0) @binding(0) var<uniform> P: Elem;
@group(0) @binding(1) var<storage, read> src: array<f32>;
@group(0) @binding(2) var<storage, read_write> dst: array<f32>;

fn flat_id(wg: vec3<u32>, nwg: vec3<u32>, li: u32) -> u32 {
    return (wg.y * nwg.x + wg.x) * 256u + li;
}

// dst = dL/dy (in place) becomes dL/dz = dL/dy * act'(z), with act' taken from src = y.
@compute @workgroup_size(256)
fn act_backward(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let i = flat_id(wg, nwg, li);
    if (i >= P.n) {
        return;
    }
    let y = src[i];
    var g = 1.0;
    if (P.act == 1u) {
        g = select(0.0, 1.0, y > 0.0);
    } else if (P.act == 2u) {
        g = 1.0 - y * y;
    }
    dst[i] = dst[i] * g;
}

// dst[dst_off + m*cols + j] = sum_r src[(m*rows + r)*cols + j]   (src: (M, rows, cols))
@compute @workgroup_size(256)
fn bias_grad(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let t = flat_id(wg, nwg, li);
    if (t >= P.models * P.cols) {
        return;
    }
    let m = t / P.cols;
    let j = t % P.cols;
    var s = 0.0;
    for (var r = 0u; r < P.rows; r = r + 1u) {
        s = s + src[(m * P.rows + r) * P.cols + j];
    }
    dst[P.dst_off + t] = s;
}

// dst = (1 - tau) dst + tau src
@compute @workgroup_size(256)
fn polyak(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let i = flat_id(wg, nwg, li);
    if (i >= P.n) {
        return;
    }
    dst[i] = (1.0 - P.tau) * dst[i] + P.tau * src[i];
}

// dst[i] = dst[i] + tau * src[i] for i < n   (axpy, alpha = tau)
@compute @workgroup_size(256)
fn axpy(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let i = flat_id(wg, nwg, li);
    if (i >= P.n) {
        return;
    }
    dst[i] = dst[i] + P.tau * src[i];
}

// dst[i] = tau * sum_c src[c*n + i] for i < n, c < rows   (partial results of `rows` chunks)
@compute @workgroup_size(256)
fn sum_blocks(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let i = flat_id(wg, nwg, li);
    if (i >= P.n) {
        return;
    }
    var s = 0.0;
    for (var c = 0u; c < P.rows; c = c + 1u) {
        s = s + src[c * P.n + i];
    }
    dst[i] = P.tau * s;
}
