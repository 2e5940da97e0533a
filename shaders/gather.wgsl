// gather.wgsl: the gathered linear layer of the context-modulated encoder input (Sec. 4.1).
// The table holds one row per group v: W(c_v) (out, in) row-major, then b(c_v) (out,).
// Bindings: `src` (x or dz), `ids` (group of each sample), `tab` (table or x), `out`.

struct Gather {
    n: u32, inp: u32, outp: u32, groups: u32,
    act: u32, _p0: u32, _p1: u32, _p2: u32,
}

@group(0) @binding(0) var<uniform> P: Gather;
@group(0) @binding(1) var<storage, read> src: array<f32>;
@group(0) @binding(2) var<storage, read> ids: array<u32>;
@group(0) @binding(3) var<storage, read> tab: array<f32>;
@group(0) @binding(4) var<storage, read_write> out: array<f32>;

fn flat_id(wg: vec3<u32>, nwg: vec3<u32>, li: u32) -> u32 {
    return (wg.y * nwg.x + wg.x) * 256u + li;
}

fn row_len() -> u32 {
    return P.outp * P.inp + P.outp;
}

// src = x (N, in), tab = table, out = y (N, out): y = act(W[g] x + b[g]); thread per (n, o)
@compute @workgroup_size(256)
fn gather_forward(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let t = flat_id(wg, nwg, li);
    if (t >= P.n * P.outp) {
        return;
    }
    let n = t / P.outp;
    let o = t % P.outp;
    let base = ids[n] * row_len();
    var z = tab[base + P.outp * P.inp + o];
    for (var k = 0u; k < P.inp; k = k + 1u) {
        z = fma(tab[base + o * P.inp + k], src[n * P.inp + k], z);
    }
    if (P.act == 1u) {
        z = max(z, 0.0);
    } else if (P.act == 2u) {
        z = tanh(clamp(z, -15.0, 15.0));
    }
    out[t] = z;
}

// src = dz (N, out), tab = table, out = dx (N, in); thread per (n, k)
@compute @workgroup_size(256)
fn gather_dx(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let t = flat_id(wg, nwg, li);
    if (t >= P.n * P.inp) {
        return;
    }
    let n = t / P.inp;
    let k = t % P.inp;
    let base = ids[n] * row_len();
    var s = 0.0;
    for (var o = 0u; o < P.outp; o = o + 1u) {
        s = fma(src[n * P.outp + o], tab[base + o * P.inp + k], s);
    }
    out[t] = s;
}

// src = dz (N, out), tab = x (N, in), out = dtable (G, out*in + out): thread per table entry,
// summing the per-sample gradients of the samples in its group (a scatter-add without atomics).
@compute @workgroup_size(256)
fn gather_dtable(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let t = flat_id(wg, nwg, li);
    let rl = row_len();
    if (t >= P.groups * rl) {
        return;
    }
    let v = t / rl;
    let r = t % rl;
    let is_w = r < P.outp * P.inp;
    var o = r - P.outp * P.inp;
    var k = 0u;
    if (is_w) {
        o = r / P.inp;
        k = r % P.inp;
    }
    var s = 0.0;
    for (var n = 0u; n < P.n; n = n + 1u) {
        if (ids[n] == v) {
            let g = src[n * P.outp + o];
            if (is_w) {
                s = fma(g, tab[n * P.inp + k], s);
            } else {
                s = s + g;
            }
        }
    }
    out[t] = s;
}
