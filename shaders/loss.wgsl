// loss.wgsl: MSE, BCE on logits and plain means, per model: grid y is the model m, whose
// n elements start at m*n; each kernel writes the elementwise gradient (scaled by 1/n, the
// model's own mean) and one partial sum per workgroup (finished by reduce.wgsl).

struct Loss {
    n: u32, _p0: u32, _p1: u32, _p2: u32,
}

@group(0) @binding(0) var<uniform> P: Loss;
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read> y: array<f32>;
@group(0) @binding(3) var<storage, read_write> grad: array<f32>;
@group(0) @binding(4) var<storage, read_write> partials: array<f32>;

var<workgroup> red: array<f32, 256>;

fn finish(v: f32, li: u32, slot: u32) {
    red[li] = v;
    workgroupBarrier();
    for (var w = 128u; w > 0u; w = w >> 1u) {
        if (li < w) {
            red[li] = red[li] + red[li + w];
        }
        workgroupBarrier();
    }
    if (li == 0u) {
        partials[slot] = red[0];
    }
}

// pred = x, target = y: grad = 2 (x - y) / n, partial = sum (x - y)^2
@compute @workgroup_size(256)
fn mse_partial(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let slot = wg.y * nwg.x + wg.x;
    let k = wg.x * 256u + li;
    let i = wg.y * P.n + k;
    var v = 0.0;
    if (k < P.n) {
        let e = x[i] - y[i];
        v = e * e;
        grad[i] = 2.0 * e / f32(P.n);
    }
    finish(v, li, slot);
}

fn softplus(z: f32) -> f32 {
    return max(z, 0.0) + log(1.0 + exp(-abs(z)));
}

fn sigmoid(z: f32) -> f32 {
    if (z >= 0.0) {
        return 1.0 / (1.0 + exp(-z));
    }
    let e = exp(z);
    return e / (1.0 + e);
}

// logits = x, labels = y: loss softplus(x) - y x, grad (sigmoid(x) - y) / n
@compute @workgroup_size(256)
fn bce_partial(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let slot = wg.y * nwg.x + wg.x;
    let k = wg.x * 256u + li;
    let i = wg.y * P.n + k;
    var v = 0.0;
    if (k < P.n) {
        let z = x[i];
        v = softplus(z) - y[i] * z;
        grad[i] = (sigmoid(z) - y[i]) / f32(P.n);
    }
    finish(v, li, slot);
}

// partial = sum x (y and grad unused)
@compute @workgroup_size(256)
fn mean_partial(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let slot = wg.y * nwg.x + wg.x;
    let k = wg.x * 256u + li;
    let i = wg.y * P.n + k;
    var v = 0.0;
    if (k < P.n) {
        v = x[i];
    }
    finish(v, li, slot);
}
