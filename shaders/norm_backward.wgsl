// norm_backward.wgsl: backward of the L2 normalisation, dz = (du - u (u . du)) / |z|,
// the row-wise dot product (cosine similarity of unit rows) and its backward. One thread per row.

struct NormB {
    rows: u32, dim: u32, _p0: u32, _p1: u32,
}

@group(0) @binding(0) var<uniform> P: NormB;
@group(0) @binding(1) var<storage, read> ua: array<f32>;
@group(0) @binding(2) var<storage, read> ub: array<f32>;
@group(0) @binding(3) var<storage, read> du: array<f32>;
@group(0) @binding(4) var<storage, read_write> out: array<f32>;

fn row_id(wg: vec3<u32>, nwg: vec3<u32>, li: u32) -> u32 {
    return (wg.y * nwg.x + wg.x) * 256u + li;
}

// ua = u, ub = norms, du = dL/du, out = dL/dz
@compute @workgroup_size(256)
fn l2_normalize_backward(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let r = row_id(wg, nwg, li);
    if (r >= P.rows) {
        return;
    }
    var proj = 0.0;
    for (var k = 0u; k < P.dim; k = k + 1u) {
        proj = proj + ua[r * P.dim + k] * du[r * P.dim + k];
    }
    let n = ub[r];
    for (var k = 0u; k < P.dim; k = k + 1u) {
        let i = r * P.dim + k;
        out[i] = (du[i] - ua[i] * proj) / n;
    }
}

// out[r] = ua[r] . ub[r]   (du unused)
@compute @workgroup_size(256)
fn rowwise_dot(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let r = row_id(wg, nwg, li);
    if (r >= P.rows) {
        return;
    }
    var s = 0.0;
    for (var k = 0u; k < P.dim; k = k + 1u) {
        s = s + ua[r * P.dim + k] * ub[r * P.dim + k];
    }
    out[r] = s;
}

// out[r, k] = ub[r] * ua[r, k]: the backward of rowwise_dot, d(a . b)/da = b (du unused)
@compute @workgroup_size(256)
fn rowwise_scale(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let r = row_id(wg, nwg, li);
    if (r >= P.rows) {
        return;
    }
    let g = ub[r];
    for (var k = 0u; k < P.dim; k = k + 1u) {
        out[r * P.dim + k] = g * ua[r * P.dim + k];
    }
}
