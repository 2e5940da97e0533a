// pairwise.wgsl: fused pairwise margin loss (ConTraIRL Eq. 7-8) on unit vectors, never
// materialising N x N. Grid x: blocks of 64 rows i of `rows_u`, one thread per row; grid y:
// chunks of `col_chunk` columns j (N = 4800: 75 x 10 workgroups, 48 000 threads). The
// workgroup stages 64 columns (with their factor ids and phases) in workgroup memory and
// every thread sweeps them, accumulating sum_j dl/dsim_ij u_j in registers and its loss. Each
// chunk writes its partial gradient to du_part[chunk][i] (summed and scaled by 1/P in
// elementwise.wgsl `sum_blocks`) and one partial loss per workgroup (finished by reduce.wgsl).
//
// mode 0 (self, rows = cols = the batch): for j != i, sim = u_i . u_j;
//   positive (same factor and |dpsi| < delta): l = 1 - sim, dl/dsim = -1;
//   negative: l = max(0, sim - eps), eps = diff margin if the factors differ, else
//   eps(dpsi) = hi - (hi - lo) * clamp((|dpsi| - delta) / (1 - delta), 0, 1).
//   Every pair is seen from both ends, so dL/du_i = sum_j g_ij u_j / P is complete and the
//   loss sum counts each pair twice (the host scales by 1 / 2P).
// mode 1 (cross, rows = A, cols = B): every pair negative with margin `margin`.

struct Pair {
    n_rows: u32, n_cols: u32, dim: u32, mode: u32,
    delta: f32, diff: f32, hi: f32, drop: f32,
    col_chunk: u32, write_loss: u32, margin: f32, _pad: u32,
}

@group(0) @binding(0) var<uniform> P: Pair;
@group(0) @binding(1) var<storage, read> rows_u: array<f32>;
@group(0) @binding(2) var<storage, read> cols_u: array<f32>;
@group(0) @binding(3) var<storage, read> rows_f: array<u32>;
@group(0) @binding(4) var<storage, read> cols_f: array<u32>;
@group(0) @binding(5) var<storage, read> rows_p: array<f32>;
@group(0) @binding(6) var<storage, read> cols_p: array<f32>;
@group(0) @binding(7) var<storage, read_write> du_part: array<f32>;
@group(0) @binding(8) var<storage, read_write> partials: array<f32>;

const WG: u32 = 64u;
const MAXD: u32 = 8u;

var<workgroup> tu: array<f32, 512>; // [WG][MAXD]
var<workgroup> tf: array<u32, 64>;
var<workgroup> tp: array<f32, 64>;
var<workgroup> red: array<f32, 64>;

@compute @workgroup_size(64)
fn pairwise_rows(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let i = wg.x * WG + li;
    let live = i < P.n_rows;
    let d = P.dim;
    var ui: array<f32, 8>;
    var gi: array<f32, 8>;
    var fi = 0u;
    var pi = 0.0;
    if (live) {
        for (var k = 0u; k < d; k = k + 1u) {
            ui[k] = rows_u[i * d + k];
        }
        if (P.mode == 0u) {
            fi = rows_f[i];
            pi = rows_p[i];
        }
    }
    var loss = 0.0;
    let c0 = wg.y * P.col_chunk;
    let c1 = min(P.n_cols, c0 + P.col_chunk);
    let ntiles = (c1 - c0 + WG - 1u) / WG;
    for (var t = 0u; t < ntiles; t = t + 1u) {
        let j = c0 + t * WG + li;
        if (j < c1) {
            for (var k = 0u; k < d; k = k + 1u) {
                tu[li * MAXD + k] = cols_u[j * d + k];
            }
            if (P.mode == 0u) {
                tf[li] = cols_f[j];
                tp[li] = cols_p[j];
            }
        }
        workgroupBarrier();
        let cnt = min(WG, c1 - (c0 + t * WG));
        if (live) {
            for (var l = 0u; l < cnt; l = l + 1u) {
                var sim = 0.0;
                for (var k = 0u; k < d; k = k + 1u) {
                    sim = sim + ui[k] * tu[l * MAXD + k];
                }
                var lv = 0.0;
                var g = 0.0;
                if (P.mode == 0u) {
                    if (c0 + t * WG + l != i) {
                        let same = tf[l] == fi;
                        let dp = abs(tp[l] - pi);
                        if (same && dp < P.delta) {
                            lv = 1.0 - sim;
                            g = -1.0;
                        } else {
                            var eps = P.diff;
                            if (same) {
                                eps = P.hi - P.drop * clamp((dp - P.delta) / (1.0 - P.delta), 0.0, 1.0);
                            }
                            if (sim > eps) {
                                lv = sim - eps;
                                g = 1.0;
                            }
                        }
                    }
                } else if (sim > P.margin) {
                    lv = sim - P.margin;
                    g = 1.0;
                }
                loss = loss + lv;
                for (var k = 0u; k < d; k = k + 1u) {
                    gi[k] = gi[k] + g * tu[l * MAXD + k];
                }
            }
        }
        workgroupBarrier();
    }
    if (live) {
        for (var k = 0u; k < d; k = k + 1u) {
            du_part[(wg.y * P.n_rows + i) * d + k] = gi[k];
        }
    }
    red[li] = select(0.0, loss, live);
    workgroupBarrier();
    for (var w = 32u; w > 0u; w = w >> 1u) {
        if (li < w) {
            red[li] = red[li] + red[li + w];
        }
        workgroupBarrier();
    }
    if (li == 0u && P.write_loss == 1u) {
        partials[wg.y * nwg.x + wg.x] = red[0];
    }
}
