//! Whole networks on both backends: an MLP batched over models trained a few AdamW steps from
//! the same seed ends with matching parameters; the ConTraIRL encoder's forward and backward
//! agree between the CPU backend and the WGSL kernels on the software adapter.

use contrairl_gpu::engine::nn::{Adam, AdamConfig, Encoder, EncoderSpec, InContext, Mlp, MlpSpec};
use contrairl_gpu::engine::testing::*;
use contrairl_gpu::engine::{Act, Backend, CpuBackend};

/// Trains `steps` AdamW steps of an MSE regression, 3 models side by side each with its own
/// mean loss; returns (losses `(steps, 3)`, final params).
fn train<B: Backend>(b: &B, steps: usize) -> (Vec<f32>, Vec<f32>) {
    let spec = MlpSpec {
        models: 3,
        sizes: vec![7, 33, 65, 2],
        hidden: Act::Relu,
        output: Act::Identity,
    };
    let batch = 37;
    let x = b.upload(&uniform(1, 3 * batch * 7, -1.0, 1.0)).unwrap();
    let target = b.upload(&uniform(2, 3 * batch * 2, -1.0, 1.0)).unwrap();
    let mut net = Mlp::new(b, spec.clone(), batch, 42).unwrap();
    let mut opt = Adam::new(
        b,
        AdamConfig {
            lr: 1e-2,
            ..AdamConfig::default()
        },
        spec.param_count(),
    )
    .unwrap();
    let n = batch * 2; // per model
    let mut dout = b.zeros(3 * n).unwrap();
    let mut losses = b.zeros(3 * steps).unwrap();
    for s in 0..steps {
        net.forward(b, &x).unwrap();
        b.mse(3, n, net.output(), &target, &mut dout, &mut losses, 3 * s)
            .unwrap();
        net.backward(b, &x, &dout, None).unwrap();
        opt.step(b, &mut net.params, &net.grads).unwrap();
    }
    (b.read(&losses).unwrap(), b.read(&net.params).unwrap())
}

#[test]
fn mlp_adam_training_learns_on_cpu() {
    let (losses, _) = train(&CpuBackend::new(), 30);
    for m in 0..3 {
        assert!(
            losses[29 * 3 + m] < 0.5 * losses[m],
            "model {m}: loss did not fall: {losses:?}"
        );
    }
}

#[test]
fn mlp_adam_training_matches_between_cpu_and_software() {
    let Some(gpu) = software_or_skip() else {
        return;
    };
    let steps = 5;
    let (l_cpu, p_cpu) = train(&CpuBackend::new(), steps);
    let (l_gpu, p_gpu) = train(&gpu, steps);
    assert_close32(
        "losses",
        &l_gpu,
        &l_cpu,
        Tol {
            rel: 1e-4,
            abs: 1e-6,
        },
    );
    assert_close32(
        "params after Adam",
        &p_gpu,
        &p_cpu,
        Tol {
            rel: 1e-4,
            abs: 1e-5,
        },
    );
}

fn encoder_outputs<B: Backend>(b: &B) -> Vec<Vec<f32>> {
    let spec = EncoderSpec::paper_dynamics(17, 5);
    let n = 301;
    let desc: Vec<f32> = (0..25).map(|i| (i % 6 == 0) as u8 as f32).collect(); // one-hot (5, 5)
    let d = b.upload(&desc).unwrap();
    let s = b.upload(&uniform(3, n * 17, -1.0, 1.0)).unwrap();
    let g = b.upload_u32(&ints(4, n, 5)).unwrap();
    let mut enc = Encoder::new(b, spec, n, 9).unwrap();
    enc.forward(b, InContext::new(&d, &s, &g)).unwrap();
    let dz = b.upload(&uniform(5, n * 4, -1.0, 1.0)).unwrap();
    enc.backward(b, InContext::new(&d, &s, &g), &dz).unwrap();
    vec![
        b.read(enc.output()).unwrap(),
        b.read(&enc.trunk.grads).unwrap(),
        b.read(&enc.input.ctx.grads).unwrap(),
    ]
}

#[test]
fn encoder_matches_between_cpu_and_software() {
    let Some(gpu) = software_or_skip() else {
        return;
    };
    let cpu = encoder_outputs(&CpuBackend::new());
    let sw = encoder_outputs(&gpu);
    for (what, (g, c)) in ["z", "trunk grads", "hyper grads"]
        .iter()
        .zip(sw.iter().zip(&cpu))
    {
        let scale = c.iter().fold(0.0f32, |m, v| m.max(v.abs())) as f64;
        assert!(scale > 0.0, "{what} is all zero");
        assert_close32(
            what,
            g,
            c,
            Tol {
                rel: 1e-3,
                abs: 1e-5 * scale,
            },
        );
    }
}
