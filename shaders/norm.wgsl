// norm.wgsl: row-wise L2 normalisation u = z / max(|z|, 1e-12), one thread per row.

struct Norm {
    rows: u32, dim: u32, _p0: u32, _p1: u32,
}

@group(0) @binding(0) var<uniform> P: Norm;
@group(0) @binding(1) var<storage, read> z: array<f32>;
@group(0) @binding(2) var<storage, read_write> u: array<f32>;
@group(0) @binding(3) var<storage, read_write> norms: array<f32>;

@compute @workgroup_size(256)
fn l2_normalize(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let r = (wg.y * nwg.x + wg.x) * 256u + li;
    if (r >= P.rows) {
        return;
    }
    var s = 0.0;
    for (var k = 0u; k < P.dim; k = k + 1u) {
        let v = z[r * P.dim + k];
        s = s + v * v;
    }
    let n = max(sqrt(s), 1e-12);
    norms[r] = n;
    for (var k = 0u; k < P.dim; k = k + 1u) {
        u[r * P.dim + k] = z[r * P.dim + k] / n;
    }
}
