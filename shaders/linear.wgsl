// linear.wgsl: tiled GEMM batched over models, with fused bias and activation.
//
// C[m, i, j] = act( sum_p A(m, i, p) * B(m, p, j) + bias[m, j] )   (or C += ... when accumulating)
// A(m, i, p) = a[a_off + m*a_sm + i*a_si + p*a_sp]; B(m, p, j) = b[b_off + m*b_sm + p*b_sp + j*b_sj];
// C is dense (M, rows, cols) at c_off. Strides let one kernel serve y = x W^T + b,
// dx = dz W and dW = dz^T x. A 64x64 output tile per workgroup (16x16 threads, 4x4 register
// block each), depth tiles of 16 staged in workgroup memory.

struct Gemm {
    rows: u32, cols: u32, depth: u32, act: u32,
    a_off: u32, a_si: u32, a_sp: u32, a_sm: u32,
    b_off: u32, b_sp: u32, b_sj: u32, b_sm: u32,
    c_off: u32, bias_off: u32, has_bias: u32, accumulate: u32,
}

@group(0) @binding(0) var<uniform> P: Gemm;
@group(0) @binding(1) var<storage, read> a: array<f32>;
@group(0) @binding(2) var<storage, read> b: array<f32>;
@group(0) @binding(3) var<storage, read> bias: array<f32>;
@group(0) @binding(4) var<storage, read_write> c: array<f32>;

const TM: u32 = 64u;
const TN: u32 = 64u;
const TK: u32 = 16u;

var<workgroup> As: array<f32, 1024>; // [TK][TM]
var<workgroup> Bs: array<f32, 1024>; // [TK][TN]

fn activate(z: f32, act: u32) -> f32 {
    if (act == 1u) {
        return max(z, 0.0);
    }
    if (act == 2u) {
        // clamp: some drivers compute tanh through exp and overflow for large |z|
        return tanh(clamp(z, -15.0, 15.0));
    }
    return z;
}

@compute @workgroup_size(16, 16, 1)
fn gemm(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let m = wg.z;
    let i0 = wg.y * TM;
    let j0 = wg.x * TN;
    let a_base = P.a_off + m * P.a_sm;
    let b_base = P.b_off + m * P.b_sm;
    var acc: array<f32, 16>;
    let ntiles = (P.depth + TK - 1u) / TK;
    for (var t = 0u; t < ntiles; t = t + 1u) {
        let p0 = t * TK;
        for (var r = 0u; r < 4u; r = r + 1u) {
            let e = li + r * 256u;
            // Neighbouring threads read neighbouring addresses: along the depth when it is
            // the contiguous axis (x W^T), else along rows / columns (dz^T x, dz W).
            var pa = e / TM;
            var ia = e % TM;
            if (P.a_sp == 1u) {
                pa = e % TK;
                ia = e / TK;
            }
            var va = 0.0;
            if (i0 + ia < P.rows && p0 + pa < P.depth) {
                va = a[a_base + (i0 + ia) * P.a_si + (p0 + pa) * P.a_sp];
            }
            As[pa * TM + ia] = va;
            var pb = e / TN;
            var jb = e % TN;
            if (P.b_sp == 1u) {
                pb = e % TK;
                jb = e / TK;
            }
            var vb = 0.0;
            if (j0 + jb < P.cols && p0 + pb < P.depth) {
                vb = b[b_base + (p0 + pb) * P.b_sp + (j0 + jb) * P.b_sj];
            }
            Bs[pb * TN + jb] = vb;
        }
        workgroupBarrier();
        for (var p = 0u; p < TK; p = p + 1u) {
            var av: array<f32, 4>;
            var bv: array<f32, 4>;
            for (var r = 0u; r < 4u; r = r + 1u) {
                av[r] = As[p * TM + lid.y * 4u + r];
                bv[r] = Bs[p * TN + lid.x * 4u + r];
            }
            for (var r = 0u; r < 4u; r = r + 1u) {
                for (var s = 0u; s < 4u; s = s + 1u) {
                    acc[r * 4u + s] = fma(av[r], bv[s], acc[r * 4u + s]);
                }
            }
        }
        workgroupBarrier();
    }
    for (var r = 0u; r < 4u; r = r + 1u) {
        let i = i0 + lid.y * 4u + r;
        for (var s = 0u; s < 4u; s = s + 1u) {
            let j = j0 + lid.x * 4u + s;
            if (i < P.rows && j < P.cols) {
                var v = acc[r * 4u + s];
                if (P.has_bias == 1u) {
                    v = v + bias[P.bias_off + m * P.cols + j];
                }
                let idx = P.c_off + (m * P.rows + i) * P.cols + j;
                if (P.accumulate == 1u) {
                    c[idx] = c[idx] + v;
                } else {
                    c[idx] = activate(v, P.act);
                }
            }
        }
    }
}
