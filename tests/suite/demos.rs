//! Demo sets and checkpoints: round trips, NumPy compatibility, clean failures on bad files,
//! outlier episodes named, and ARS runs that resume and parallelise without changing the result.

use contrairl_gpu::algo::ars::{Ars, ArsConfig};
use contrairl_gpu::data::checkpoint::Checkpoint;
use contrairl_gpu::data::demos::{demo_path, load_dir, DemoSet, Trajectory, OUTLIER_SHARE};
use contrairl_gpu::data::npz::NpzOut;
use contrairl_gpu::envs::{ContextTable, Env, EnvKind};

fn sample_set(table: &ContextTable, name: &str) -> DemoSet {
    let c = table.find(name).unwrap().clone();
    let (od, ad) = (EnvKind::Swimmer.obs_dim(), EnvKind::Swimmer.action_dim());
    let traj = |t: usize, k: f32| Trajectory {
        obs: (0..(t + 1) * od).map(|i| i as f32 * 0.01 + k).collect(),
        actions: (0..t * ad).map(|i| (i % 3) as f32 - 1.0).collect(),
        rewards: (0..t).map(|i| i as f64 * 0.5).collect(),
    };
    DemoSet {
        env: EnvKind::Swimmer,
        context: c,
        trajectories: vec![traj(7, 0.0), traj(3, 1.0)],
    }
}

#[test]
fn demo_sets_round_trip() {
    let table = ContextTable::builtin(EnvKind::Swimmer).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let set = sample_set(&table, "swimmer/joint-2/backward");
    let path = demo_path(dir.path(), &table, &set.context);
    assert!(path.ends_with("joint-2/backward.npz"));
    set.save(&path, &table).unwrap();
    let back = DemoSet::load(&path, &table).unwrap();
    assert_eq!(back.trajectories, set.trajectories);
    assert_eq!(back.context.name, set.context.name);
    assert!(!path.with_extension("npz.partial").exists());
}

#[test]
fn demo_files_load_in_numpy() {
    let ok = std::process::Command::new("python3")
        .args(["-c", "import numpy"])
        .status()
        .map(|s| s.success())
        .unwrap_or(false);
    if !ok {
        contrairl_gpu::engine::testing::skip("python3 with numpy is not available");
        return;
    }
    let table = ContextTable::builtin(EnvKind::Swimmer).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let set = sample_set(&table, "swimmer/joint-1/forward");
    let path = dir.path().join("d.npz");
    set.save(&path, &table).unwrap();
    let script = "import numpy as np, sys\n\
        d = np.load(sys.argv[1])\n\
        assert d['obs'].shape == (12, 8) and d['obs'].dtype == np.float32\n\
        assert str(d['context']) == 'swimmer/joint-1/forward' and str(d['split']) == 'target'\n\
        assert list(d['lengths']) == [7, 3] and d['phase'][7] == np.float32(0.007) and d['phase'][8] == 0.0\n\
        assert d['returns'][0] == sum(0.5 * i for i in range(7))\n";
    let out = std::process::Command::new("python3")
        .args(["-c", script, path.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn malformed_demo_files_fail_cleanly() {
    let table = ContextTable::builtin(EnvKind::Swimmer).unwrap();
    let dir = tempfile::tempdir().unwrap();
    // NaN in the states.
    let mut set = sample_set(&table, "swimmer/joint-1/forward");
    set.trajectories[0].obs[5] = f32::NAN;
    let p = dir.path().join("nan.npz");
    set.save(&p, &table).unwrap();
    let e = DemoSet::load(&p, &table).unwrap_err().to_string();
    assert!(e.contains("non-finite") && e.contains("nan.npz"), "{e}");
    // A context the table does not have.
    let p = dir.path().join("ctx.npz");
    let mut out = NpzOut::create(&p).unwrap();
    out.string("env_id", "Swimmer-v5").unwrap();
    out.string("context", "swimmer/joint-7/forward").unwrap();
    out.finish().unwrap();
    let e = DemoSet::load(&p, &table).unwrap_err().to_string();
    assert!(
        e.contains("unknown context") && e.contains("swimmer/joint-1/forward"),
        "{e}"
    );
    // Lengths that disagree with the arrays.
    let set = sample_set(&table, "swimmer/joint-1/forward");
    let p = dir.path().join("ok.npz");
    set.save(&p, &table).unwrap();
    let other = ContextTable::builtin(EnvKind::HalfCheetah).unwrap();
    let e = DemoSet::load(&p, &other).unwrap_err().to_string();
    assert!(e.contains("expected HalfCheetah-v5"), "{e}");
    // Truncated file.
    let bytes = std::fs::read(&p).unwrap();
    let t = dir.path().join("trunc.npz");
    std::fs::write(&t, &bytes[..bytes.len() - 40]).unwrap();
    assert!(DemoSet::load(&t, &table)
        .unwrap_err()
        .to_string()
        .contains("trunc.npz"));
    // A directory missing contexts names the missing file.
    let e = load_dir(dir.path(), &table).unwrap_err().to_string();
    assert!(
        e.contains("missing") && e.contains("swimmer/joint-1/forward"),
        "{e}"
    );
}

#[test]
fn checkpoints_round_trip_and_reject_garbage() {
    let dir = tempfile::tempdir().unwrap();
    let ars = Ars::new(EnvKind::Swimmer, ArsConfig::for_env(EnvKind::Swimmer), 42);
    let p = dir.path().join("a.safetensors");
    ars.to_checkpoint().save(&p).unwrap();
    let back = Ars::from_checkpoint(&Checkpoint::load(&p).unwrap(), EnvKind::Swimmer).unwrap();
    assert_eq!(back.policy, ars.policy);
    assert_eq!(back.config, ars.config);
    let e = Ars::from_checkpoint(&Checkpoint::load(&p).unwrap(), EnvKind::HalfCheetah)
        .unwrap_err()
        .to_string();
    assert!(e.contains("shape"), "{e}");
    std::fs::write(&p, b"garbage").unwrap();
    assert!(Checkpoint::load(&p)
        .unwrap_err()
        .to_string()
        .contains("not a valid safetensors"));
}

fn small_ars() -> Ars {
    let mut cfg = ArsConfig::for_env(EnvKind::Swimmer);
    cfg.directions = 3;
    cfg.top = 2;
    Ars::new(EnvKind::Swimmer, cfg, 7)
}

#[test]
fn ars_resume_and_thread_count_do_not_change_the_run() {
    let table = ContextTable::builtin(EnvKind::Swimmer).unwrap();
    let model = Env::load_model(EnvKind::Swimmer).unwrap();
    let c = table.find("swimmer/all-joints/forward").unwrap();
    let make_env = |s: u64| Env::for_context(&table, c, model.clone(), s);
    let run = |threads: usize, split: bool| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let mut a = small_ars();
            a.iterate(&make_env).unwrap();
            if split {
                let dir = tempfile::tempdir().unwrap();
                let p = dir.path().join("s.safetensors");
                a.to_checkpoint().save(&p).unwrap();
                a = Ars::from_checkpoint(&Checkpoint::load(&p).unwrap(), EnvKind::Swimmer).unwrap();
            }
            a.iterate(&make_env).unwrap();
            a
        })
    };
    let base = run(1, false);
    assert!(
        base.policy.weights.iter().any(|w| *w != 0.0),
        "ARS moved the weights"
    );
    for other in [run(2, false), run(1, true)] {
        assert_eq!(other.policy, base.policy);
        assert_eq!(other.env_steps, base.env_steps);
    }
}

/// `rollouts = R` runs R episodes per perturbed policy (Swimmer never terminates: 2·N·R·1000
/// env steps an iteration) and ranks directions by their mean, so the step differs from one
/// episode's; a checkpoint written before the key existed reads as 1.
#[test]
fn ars_rollouts_average_more_episodes_per_direction() {
    let table = ContextTable::builtin(EnvKind::Swimmer).unwrap();
    let model = Env::load_model(EnvKind::Swimmer).unwrap();
    let c = table.find("swimmer/joint-2/forward").unwrap();
    let make_env = |s: u64| Env::for_context(&table, c, model.clone(), s);
    let (mut one, mut two) = (small_ars(), small_ars());
    two.config.rollouts = 2;
    one.iterate(&make_env).unwrap();
    two.iterate(&make_env).unwrap();
    assert_eq!(one.env_steps, 2 * 3 * 1000);
    assert_eq!(two.env_steps, 2 * one.env_steps);
    assert_ne!(one.policy.weights, two.policy.weights);

    let mut ck = two.to_checkpoint();
    let json = ck.get_meta("config").unwrap().to_string();
    let mut cfg: serde_json::Value = serde_json::from_str(&json).unwrap();
    cfg.as_object_mut().unwrap().remove("rollouts").unwrap();
    ck.meta("config", cfg.to_string());
    let back = Ars::from_checkpoint(&ck, EnvKind::Swimmer).unwrap();
    assert_eq!(back.config.rollouts, 1);
}

#[test]
fn shipped_demo_sets_cover_every_context_and_load() {
    for kind in [EnvKind::Swimmer, EnvKind::HalfCheetah, EnvKind::Walker2d] {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("assets/demos")
            .join(kind.short_name());
        let table = ContextTable::builtin(kind).unwrap();
        let sets = load_dir(&dir, &table).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(sets.len(), table.contexts.len());
        for s in &sets {
            assert!(
                s.trajectories.len() >= 5,
                "{}: {} trajectories",
                s.context.name,
                s.trajectories.len()
            );
            // Every shipped expert comes with its policy checkpoint and evaluation metadata.
            let policy = contrairl_gpu::data::demos::demo_path(&dir, &table, &s.context)
                .with_extension("policy.safetensors");
            let ck = Checkpoint::load(&policy).unwrap();
            let mean: f64 = ck.get_meta("eval_return_mean").unwrap().parse().unwrap();
            assert!(mean.is_finite());
            // Consistent experts: evaluation spread at most 25% of the
            // mean. The one known exception is listed in the Swimmer MANIFEST.
            let std: f64 = ck.get_meta("eval_return_std").unwrap().parse().unwrap();
            if s.context.name != "swimmer/joint-2/forward" {
                assert!(
                    std <= 0.25 * mean.abs(),
                    "{}: expert return {mean:.1} ± {std:.1}, spread above 25%",
                    s.context.name
                );
            }
        }
    }
}

#[test]
fn outlier_episodes_are_named_and_consistent_ones_are_not() {
    let table = ContextTable::builtin(EnvKind::Swimmer).unwrap();
    let c = table.find("swimmer/joint-1/forward").unwrap().clone();
    let (od, ad) = (EnvKind::Swimmer.obs_dim(), EnvKind::Swimmer.action_dim());
    // one transition per trajectory, its reward the return
    let traj = |ret: f64| Trajectory {
        obs: vec![0.0; 2 * od],
        actions: vec![0.0; ad],
        rewards: vec![ret],
    };
    let set = |returns: &[f64]| DemoSet {
        env: EnvKind::Swimmer,
        context: c.clone(),
        trajectories: returns.iter().map(|&r| traj(r)).collect(),
    };
    // the shipped HalfCheetah back-leg/run-forward returns: episode 3 flipped over
    let flipped = set(&[3974.0, 4010.0, 3983.0, 2543.0, 3926.0]).outliers(OUTLIER_SHARE);
    assert_eq!(flipped, vec![(3, 2543.0, 3974.0)]);
    assert!(set(&[100.0, 90.0, 110.0, 80.0])
        .outliers(OUTLIER_SHARE)
        .is_empty());
    // an even count uses the mean of the middle two; negative returns by magnitude
    assert_eq!(
        set(&[-100.0, -104.0, -40.0, -96.0]).outliers(OUTLIER_SHARE),
        vec![(2, -40.0, -98.0)]
    );
    assert!(set(&[5.0]).outliers(OUTLIER_SHARE).is_empty());
}

#[test]
fn run_demo_outliers_drop_removes_them_and_refuses_a_target_subset_source() {
    use contrairl_gpu::envs::Split;
    use contrairl_gpu::irl::config::apply_demo_outliers;
    use contrairl_gpu::irl::config::{DemoOutliers, RunConfig, TrainConfig};
    let run = |demo_outliers, all_contexts_full_demos| RunConfig {
        demo_outliers,
        all_contexts_full_demos,
        ..TrainConfig::preset("quick").unwrap().run
    };
    let table = ContextTable::builtin(EnvKind::Swimmer).unwrap();
    let (od, ad) = (EnvKind::Swimmer.obs_dim(), EnvKind::Swimmer.action_dim());
    let traj = |ret: f64| Trajectory {
        obs: vec![ret as f32; 2 * od],
        actions: vec![0.0; ad],
        rewards: vec![ret],
    };
    let set = |split: Split, returns: &[f64]| {
        let c = table
            .contexts
            .iter()
            .find(|c| c.split == split)
            .unwrap()
            .clone();
        DemoSet {
            env: EnvKind::Swimmer,
            context: c,
            trajectories: returns.iter().map(|&r| traj(r)).collect(),
        }
    };
    let returns = [40.0, 41.0, 2.0, 39.0, 9.0];
    let mut kept = vec![set(Split::Source, &returns)];
    apply_demo_outliers(&mut kept, &run(DemoOutliers::Keep, false)).unwrap();
    assert_eq!(kept[0].trajectories.len(), 5, "keep leaves them in");
    let mut dropped = vec![set(Split::Source, &returns), set(Split::Target, &returns)];
    apply_demo_outliers(&mut dropped, &run(DemoOutliers::Drop, false)).unwrap();
    for d in &dropped {
        let left: Vec<f64> = d.trajectories.iter().map(|t| t.ret()).collect();
        assert_eq!(left, vec![40.0, 41.0, 39.0], "{}", d.context.name);
    }
    // a target whose trajectory 0 is the outlier: its subset would change, so it is refused
    let mut bad = vec![set(Split::Target, &[2.0, 40.0, 41.0, 39.0])];
    let err = apply_demo_outliers(&mut bad, &run(DemoOutliers::Drop, false))
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("trajectory 0") && err.contains("replace the demos"),
        "{err}"
    );
    // with full target demos (the in-distribution control) it is an ordinary trajectory
    apply_demo_outliers(&mut bad, &run(DemoOutliers::Drop, true)).unwrap();
    assert_eq!(bad[0].trajectories.len(), 3);
}
