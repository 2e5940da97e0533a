//! Environment semantics beyond the reference replay: contexts, determinism, bad input.

use contrairl_gpu::data::reference::ReferenceRollout;
use contrairl_gpu::envs::{ContextTable, Env, EnvKind, Split, Task, VecEnv};
use contrairl_gpu::mujoco::Model;

#[test]
fn context_tables_match_the_paper_counts() {
    // (env, dynamics, goals, contexts, targets) as printed in the paper's appendix tables.
    let want = [
        (EnvKind::Ant, 14, 4, 56, 12),
        (EnvKind::HalfCheetah, 3, 4, 12, 3),
        (EnvKind::Walker2d, 3, 4, 12, 3),
        (EnvKind::Swimmer, 3, 2, 6, 3),
    ];
    for (kind, nd, ng, nc, nt) in want {
        let t = ContextTable::builtin(kind).unwrap();
        assert_eq!(
            (t.dynamics.len(), t.goals.len(), t.contexts.len()),
            (nd, ng, nc),
            "{kind}"
        );
        assert_eq!(t.of_split(Split::Target).count(), nt, "{kind} targets");
        // Every target pairs a dynamics and a goal that each appear in some source context.
        for c in t.of_split(Split::Target) {
            assert!(
                t.of_split(Split::Source).any(|s| s.dynamics == c.dynamics),
                "{}",
                c.name
            );
            assert!(
                t.of_split(Split::Source).any(|s| s.goal == c.goal),
                "{}",
                c.name
            );
        }
    }
}

#[test]
fn every_context_builds_and_disables_its_actuators() {
    for kind in EnvKind::PAPER {
        let table = ContextTable::builtin(kind).unwrap();
        let model = Env::load_model(kind).unwrap();
        for c in &table.contexts {
            let task = Task::for_context(&table, c, &model).unwrap();
            let n_joints = table.dynamics_of(c).disabled_joints.len();
            assert_eq!(task.disabled_actuators.len(), n_joints, "{}", c.name);
        }
    }
    let table = ContextTable::builtin(EnvKind::HalfCheetah).unwrap();
    let ctx = table.find("halfcheetah/front-leg/run-forward").unwrap();
    let model = Env::load_model(EnvKind::HalfCheetah).unwrap();
    assert_eq!(
        Task::for_context(&table, ctx, &model)
            .unwrap()
            .disabled_actuators,
        vec![3, 4, 5]
    );
}

#[test]
fn a_disabled_leg_gets_zero_control() {
    let table = ContextTable::builtin(EnvKind::HalfCheetah).unwrap();
    let model = Env::load_model(EnvKind::HalfCheetah).unwrap();
    let crippled = table.find("back-leg/run-forward").unwrap();
    // Pushing only the back-leg actuators: with them disabled the result equals a zero action.
    let push = [1.0f32, 1.0, 1.0, 0.0, 0.0, 0.0];
    let mut a = Env::for_context(&table, crippled, model.clone(), 3).unwrap();
    let mut b = Env::for_context(&table, crippled, model.clone(), 3).unwrap();
    let ra = a.step(&push).unwrap();
    let rb = b.step(&[0.0; 6]).unwrap();
    assert_eq!(a.obs(), b.obs());
    assert_eq!(
        ra.reward, rb.reward,
        "ctrl cost is charged on the applied (masked) controls"
    );
    let full = table.find("full/run-forward").unwrap();
    let mut c = Env::for_context(&table, full, model, 3).unwrap();
    c.step(&push).unwrap();
    assert_ne!(a.obs(), c.obs());
}

#[test]
fn goal_factors_shape_the_forward_term() {
    let run = Task {
        disabled_actuators: vec![],
        direction: [-1.0, 0.0],
        target_speed: None,
    };
    assert_eq!(run.forward_term(2.0, 0.0), -2.0);
    let walk = Task {
        disabled_actuators: vec![],
        direction: [1.0, 0.0],
        target_speed: Some(1.5),
    };
    assert_eq!(walk.forward_term(1.5, 0.0), 1.5);
    assert_eq!(walk.forward_term(3.0, 0.0), 0.0);
    assert_eq!(walk.forward_term(0.5, 0.0), 0.5);
    let left = Task {
        disabled_actuators: vec![],
        direction: [0.0, 1.0],
        target_speed: None,
    };
    assert_eq!(left.forward_term(5.0, 0.25), 0.25);
}

#[test]
fn truncation_is_distinct_from_termination() {
    let mut env = Env::gymnasium(EnvKind::Swimmer, 0).unwrap();
    for t in 0..1000 {
        let out = env.step(&[0.1, -0.1]).unwrap();
        assert!(!out.terminated);
        assert_eq!(out.truncated, t == 999);
    }
    assert!(
        env.step(&[0.0, 0.0]).is_err(),
        "stepping past the end is an error"
    );
    // Walker2d falls over under a zero action: termination, not truncation.
    let mut w = Env::gymnasium(EnvKind::Walker2d, 0).unwrap();
    let end = (0..1000)
        .map(|_| w.step(&[0.0; 6]).unwrap())
        .find(|o| o.terminated || o.truncated)
        .unwrap();
    assert!(end.terminated && !end.truncated);
}

#[test]
fn vec_env_is_identical_for_any_thread_count() {
    let table = ContextTable::builtin(EnvKind::Ant).unwrap();
    let model = Env::load_model(EnvKind::Ant).unwrap();
    let run = |threads: usize| {
        let envs = table.contexts[..6]
            .iter()
            .enumerate()
            .map(|(i, c)| Env::for_context(&table, c, model.clone(), 100 + i as u64).unwrap())
            .collect();
        let mut v = VecEnv::new(envs, threads).unwrap();
        let mut rewards = Vec::new();
        for t in 0..60 {
            let actions: Vec<f32> = (0..6 * 8)
                .map(|i| ((i * 7 + t * 3) % 11) as f32 / 5.5 - 1.0)
                .collect();
            let s = v.step(&actions).unwrap();
            rewards.extend(s.outcomes.iter().map(|o| o.reward));
        }
        let mut obs = Vec::new();
        v.observations(&mut obs);
        (rewards, obs)
    };
    assert_eq!(run(1), run(2));
}

#[test]
fn reset_noise_is_seeded() {
    let a = Env::gymnasium(EnvKind::HalfCheetah, 7)
        .unwrap()
        .obs()
        .to_vec();
    let b = Env::gymnasium(EnvKind::HalfCheetah, 7)
        .unwrap()
        .obs()
        .to_vec();
    let c = Env::gymnasium(EnvKind::HalfCheetah, 8)
        .unwrap()
        .obs()
        .to_vec();
    assert_eq!(a, b);
    assert_ne!(a, c);
    assert!(
        a.iter().take(8).all(|q| q.abs() <= 0.1 + 1e-12),
        "qpos noise is U(-0.1, 0.1)"
    );
}

#[test]
fn bad_actions_are_errors_not_nan() {
    let mut env = Env::gymnasium(EnvKind::Swimmer, 0).unwrap();
    assert!(env
        .step(&[f32::NAN, 0.0])
        .unwrap_err()
        .to_string()
        .contains("non-finite"));
    assert!(env
        .step(&[0.0])
        .unwrap_err()
        .to_string()
        .contains("expects 2"));
}

#[test]
fn unstable_physics_is_an_error() {
    let mut env = Env::gymnasium(EnvKind::Swimmer, 0).unwrap();
    let qvel = vec![1e300; 5];
    let qpos = env.data().qpos().to_vec();
    env.reset_to(&qpos, &qvel).unwrap();
    let err = env.step(&[0.0, 0.0]).unwrap_err().to_string();
    assert!(err.contains("unstable"), "{err}");
}

#[test]
fn bad_models_give_mujoco_errors() {
    let err = Model::from_xml_str(
        "<mujoco><worldbody><body></worldbody></mujoco>",
        "broken.xml",
    )
    .err()
    .unwrap()
    .to_string();
    assert!(err.contains("broken.xml") && err.contains("XML"), "{err}");
    let err = Model::from_xml_file(std::path::Path::new("/nonexistent/model.xml"))
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("does not exist"), "{err}");
}

#[test]
fn unknown_names_list_the_valid_ones() {
    let err = "hopper".parse::<EnvKind>().unwrap_err().to_string();
    assert!(
        err.contains("halfcheetah") && err.contains("swimmer"),
        "{err}"
    );
    let table = ContextTable::builtin(EnvKind::Swimmer).unwrap();
    let err = table
        .find("swimmer/joint-3/forward")
        .unwrap_err()
        .to_string();
    assert!(err.contains("swimmer/joint-1/forward"), "{err}");
    assert_eq!(table.find("joint-2/backward").unwrap().split, Split::Target);
    assert_eq!("Walker".parse::<EnvKind>().unwrap(), EnvKind::Walker2d);
    assert_eq!(
        "HalfCheetah-v5".parse::<EnvKind>().unwrap(),
        EnvKind::HalfCheetah
    );
}

#[test]
fn context_file_typos_are_reported() {
    let good = include_str!("../../assets/contexts/swimmer.toml");
    let cases = [
        (
            good.replace("disabled_joints", "disabled_jionts"),
            "disabled_jionts",
        ),
        (
            good.replace("dynamics = \"joint-2\"", "dynamics = \"joint-9\""),
            "unknown dynamics factor `joint-9`",
        ),
        (
            good.replace("split = \"target\"", "split = \"tagret\""),
            "tagret",
        ),
        (
            good.replace("env = \"swimmer\"", "env = \"swimer\""),
            "unknown environment",
        ),
        (good.replace("[1.0, 0.0]", "[2.0, 0.0]"), "unit vector"),
    ];
    for (text, needle) in cases {
        let err = ContextTable::parse(&text, "edited.toml")
            .unwrap_err()
            .to_string();
        assert!(
            err.contains(needle) && err.contains("edited.toml"),
            "{needle}: {err}"
        );
    }
}

#[test]
fn malformed_reference_files_fail_cleanly() {
    let dir = tempfile::tempdir().unwrap();
    let not_zip = dir.path().join("junk.npz");
    std::fs::write(&not_zip, b"this is not a zip file").unwrap();
    assert!(ReferenceRollout::load(&not_zip)
        .unwrap_err()
        .to_string()
        .contains("cannot open"));
    let src = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../shared/reference/gymnasium-v5/Swimmer-v5_seed0.npz");
    if src.is_file() {
        let bytes = std::fs::read(&src).unwrap();
        let truncated = dir.path().join("truncated.npz");
        std::fs::write(&truncated, &bytes[..bytes.len() / 2]).unwrap();
        let err = ReferenceRollout::load(&truncated).unwrap_err().to_string();
        assert!(err.contains("truncated.npz"), "{err}");
    } else {
        contrairl_gpu::engine::testing::skip("truncated-file case: ../shared/reference is absent");
    }
}
