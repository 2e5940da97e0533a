// layout.wgsl: row-wise concatenation of two matrices and its backward (the split), e.g. the
// SAC critic's input [obs | act]. One thread per output element.

struct Layout {
    rows: u32, da: u32, db: u32, _pad: u32,
}

@group(0) @binding(0) var<uniform> P: Layout;
@group(0) @binding(1) var<storage, read> in_a: array<f32>;
@group(0) @binding(2) var<storage, read> in_b: array<f32>;
@group(0) @binding(3) var<storage, read_write> out_a: array<f32>;
@group(0) @binding(4) var<storage, read_write> out_b: array<f32>;

fn flat_id(wg: vec3<u32>, nwg: vec3<u32>, li: u32) -> u32 {
    return (wg.y * nwg.x + wg.x) * 256u + li;
}

// out_a (rows, da + db) = [in_a (rows, da) | in_b (rows, db)]   (out_b unused)
@compute @workgroup_size(256)
fn concat_cols(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let t = flat_id(wg, nwg, li);
    let w = P.da + P.db;
    if (t >= P.rows * w) {
        return;
    }
    let r = t / w;
    let c = t % w;
    if (c < P.da) {
        out_a[t] = in_a[r * P.da + c];
    } else {
        out_a[t] = in_b[r * P.db + c - P.da];
    }
}

// in_a (rows, da + db) split into out_a (rows, da) and out_b (rows, db)   (in_b unused)
@compute @workgroup_size(256)
fn split_cols(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let t = flat_id(wg, nwg, li);
    let w = P.da + P.db;
    if (t >= P.rows * w) {
        return;
    }
    let r = t / w;
    let c = t % w;
    if (c < P.da) {
        out_a[r * P.da + c] = in_a[t];
    } else {
        out_b[r * P.db + c - P.da] = in_a[t];
    }
}
