// reduce.wgsl: final sum of per-workgroup partials, one workgroup per block m (grid y):
// dst[out_at + m] = scale * sum(src[m*n .. (m+1)*n]).

struct Red {
    n: u32, out_at: u32, scale: f32, _pad: u32,
}

@group(0) @binding(0) var<uniform> P: Red;
@group(0) @binding(1) var<storage, read> src: array<f32>;
@group(0) @binding(2) var<storage, read_write> dst: array<f32>;

var<workgroup> red: array<f32, 256>;

@compute @workgroup_size(256)
fn reduce_final(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let base = wg.y * P.n;
    var s = 0.0;
    for (var i = li; i < P.n; i = i + 256u) {
        s = s + src[base + i];
    }
    red[li] = s;
    workgroupBarrier();
    for (var w = 128u; w > 0u; w = w >> 1u) {
        if (li < w) {
            red[li] = red[li] + red[li + w];
        }
        workgroupBarrier();
    }
    if (li == 0u) {
        dst[P.out_at + wg.y] = red[0] * P.scale;
    }
}
