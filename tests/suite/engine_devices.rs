//! Device selection and device failures: `--device gpu` without a hardware adapter is a
//! clear error listing what exists, `auto` never silently takes the software adapter, and a
//! wait that outlives its timeout is an error, not a hang.

use std::time::Duration;

use contrairl_gpu::engine::devices::list;
use contrairl_gpu::engine::testing::{ints, software_or_skip, uniform, unit_rows};
use contrairl_gpu::engine::{
    select, Backend, DeviceRequest, EngineError, PairwiseSpec, SelectedBackend,
};

#[test]
fn gpu_request_without_hardware_names_the_adapters_found() {
    let adapters = list();
    let hardware = adapters.iter().any(|a| !a.is_software);
    match select(DeviceRequest::Gpu) {
        Ok(SelectedBackend::Gpu(g)) => assert!(
            hardware,
            "took {} although no hardware adapter is listed",
            g.name()
        ),
        Ok(SelectedBackend::Cpu(_)) => panic!("--device gpu must never fall back to the cpu"),
        Err(e) => {
            assert!(
                !hardware,
                "a hardware adapter exists but selection failed: {e}"
            );
            let msg = e.to_string();
            assert!(matches!(e, EngineError::NoAdapter { .. }), "{msg}");
            assert!(msg.contains("hardware GPU"), "{msg}");
            for a in &adapters {
                assert!(msg.contains(&a.name), "`{msg}` does not list {}", a.name);
            }
        }
    }
}

#[test]
fn auto_takes_hardware_or_cpu_never_software() {
    let hardware = list().iter().any(|a| !a.is_software);
    match select(DeviceRequest::Auto).unwrap() {
        SelectedBackend::Gpu(g) => {
            assert!(
                hardware && !g.adapter().is_software,
                "auto took {}",
                g.name()
            )
        }
        SelectedBackend::Cpu(_) => assert!(!hardware, "auto ignored a hardware adapter"),
    }
}

#[test]
fn a_wait_past_the_timeout_is_an_error() {
    let Some(b) = software_or_skip() else {
        return;
    };
    let b = b.with_timeout(Duration::from_millis(1));
    // ≈ 0.7 s of work on lavapipe: far beyond a 1 ms limit
    let n = 4800;
    let spec = PairwiseSpec::paper(n, 4);
    let u = b.upload(&unit_rows(1, n, 4)).unwrap();
    let f = b.upload_u32(&ints(2, n, 3)).unwrap();
    let p = b.upload(&uniform(3, n, 0.0, 1.0)).unwrap();
    let (mut du, mut loss) = (b.zeros(n * 4).unwrap(), b.zeros(1).unwrap());
    b.pairwise_margin(&spec, &u, &f, &p, &mut du, &mut loss, 0)
        .unwrap();
    match b.read(&loss) {
        Err(EngineError::Timeout { seconds, .. }) => assert!(seconds < 0.01),
        other => panic!("expected a timeout, got {other:?}"),
    }
}

/// More dispatches than the uniform arena holds between two reads: the backend submits in
/// the middle and reuses the arena; the result must equal the closed form.
#[test]
fn long_recordings_submit_midway_and_stay_correct() {
    let Some(b) = software_or_skip() else {
        return;
    };
    let n = 1000;
    let (t0, s) = (uniform(1, n, -1.0, 1.0), uniform(2, n, -1.0, 1.0));
    let source = b.upload(&s).unwrap();
    let mut target = b.upload(&t0).unwrap();
    let (tau, k) = (0.01f32, 2500);
    for _ in 0..k {
        b.polyak(tau, &source, &mut target).unwrap();
    }
    let decay = (1.0 - tau as f64).powi(k);
    let want: Vec<f64> = t0
        .iter()
        .zip(&s)
        .map(|(&t, &s)| decay * t as f64 + (1.0 - decay) * s as f64)
        .collect();
    let got = b.read(&target).unwrap();
    contrairl_gpu::engine::testing::assert_close(
        "2500 recorded Polyak steps",
        &got,
        &want,
        contrairl_gpu::engine::testing::Tol {
            rel: 1e-4,
            abs: 1e-4,
        },
    );
}

/// `write` after recorded work: the recorded kernels see the old contents.
#[test]
fn writes_do_not_overtake_recorded_work() {
    let Some(b) = software_or_skip() else {
        return;
    };
    let mut source = b.upload(&[1.0; 8]).unwrap();
    let mut target = b.upload(&[0.0; 8]).unwrap();
    b.polyak(1.0, &source, &mut target).unwrap(); // target = source (recorded, not run)
    b.write(&mut source, &[5.0; 8]).unwrap();
    assert_eq!(b.read(&target).unwrap(), vec![1.0; 8]);
    assert_eq!(b.read(&source).unwrap(), vec![5.0; 8]);
}
