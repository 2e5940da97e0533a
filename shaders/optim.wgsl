// optim.wgsl: AdamW over a whole flat parameter buffer in one dispatch.
// p -= lr*wd*p; m = b1 m + (1-b1) g; v = b2 v + (1-b2) g^2; p -= lr (m/c1) / (sqrt(v/c2) + eps)
// with host-computed bias corrections c1 = 1 - b1^t, c2 = 1 - b2^t (same op order as the CPU).

struct Adam {
    n: u32, _p0: u32, _p1: u32, _p2: u32,
    lr: f32, beta1: f32, beta2: f32, eps: f32,
    weight_decay: f32, c1: f32, c2: f32, _p3: u32,
}

@group(0) @binding(0) var<uniform> P: Adam;
@group(0) @binding(1) var<storage, read_write> params: array<f32>;
@group(0) @binding(2) var<storage, read> grads: array<f32>;
@group(0) @binding(3) var<storage, read_write> m1: array<f32>;
@group(0) @binding(4) var<storage, read_write> m2: array<f32>;

@compute @workgroup_size(256)
fn adam(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let i = (wg.y * nwg.x + wg.x) * 256u + li;
    if (i >= P.n) {
        return;
    }
    let g = grads[i];
    var x = params[i];
    x = x - P.lr * P.weight_decay * x;
    let mn = P.beta1 * m1[i] + (1.0 - P.beta1) * g;
    let vn = P.beta2 * m2[i] + (1.0 - P.beta2) * g * g;
    let mhat = mn / P.c1;
    let vhat = vn / P.c2;
    x = x - P.lr * mhat / (sqrt(vhat) + P.eps);
    params[i] = x;
    m1[i] = mn;
    m2[i] = vn;
}
