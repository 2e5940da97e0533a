//! The binary's user-facing behaviour: listings, replay verdicts and clear errors (exit 2,
//! one `error:` line, never a panic trace).

use std::process::Command;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_contrairl-gpu"))
}

fn run(args: &[&str]) -> (i32, String, String) {
    let out = bin().args(args).output().unwrap();
    let s = |b: Vec<u8>| String::from_utf8(b).unwrap();
    (
        out.status.code().unwrap_or(-1),
        s(out.stdout),
        s(out.stderr),
    )
}

#[test]
fn envs_lists_contexts_with_splits() {
    let (code, out, _) = run(&["envs", "--env", "halfcheetah"]);
    assert_eq!(code, 0);
    assert!(
        out.contains("halfcheetah/front-leg/walk-forward") && out.contains("target"),
        "{out}"
    );
    assert!(out.contains("9 source, 3 target"), "{out}");
}

/// `bench` states the CPU's measured peak and each GFLOP/s case's fraction of it and CPU
/// share (quick sizes, the MLP cases and the whole SAC update, 1 ms per case: seconds).
#[test]
fn bench_prints_the_peak_and_each_case_against_it() {
    let (code, out, err) = run(&[
        "bench",
        "--device",
        "cpu",
        "--quick",
        "--only",
        "mlp",
        "--only",
        "sac",
        "--min-time-ms",
        "1",
    ]);
    assert_eq!(code, 0, "{err}");
    for want in [
        "fp32 FMA bound: ",
        "GEMM 1024×1024×1024: ",
        "SIMD",
        "%peak",
        "cpu%",
    ] {
        assert!(out.contains(want), "no `{want}` in\n{out}");
    }
    for case in ["MLP fwd+bwd (SAC critic, quick)", "SAC update (quick)"] {
        let row = out
            .lines()
            .find(|l| l.starts_with(case))
            .unwrap_or_else(|| panic!("no `{case}` row in\n{out}"));
        let peak: f64 = row.split_whitespace().last().unwrap().parse().unwrap();
        assert!(peak.is_finite() && peak > 0.0, "{row}");
    }
    // --quick leaves the paper-size update out
    assert!(!out.contains("SAC update (paper)"), "{out}");
}

#[test]
fn rollout_prints_returns_and_terms() {
    let (code, out, err) = run(&[
        "rollout",
        "--env",
        "swimmer",
        "--context",
        "swimmer/joint-1/forward",
        "--episodes",
        "2",
        "--policy",
        "zero",
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(
        out.contains("episode   1")
            && out.contains("return over 2 episodes")
            && out.contains("ctrl"),
        "{out}"
    );
}

#[test]
fn bad_input_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let bad_xml = dir.path().join("bad.xml");
    std::fs::write(&bad_xml, "<mujoco><worldbody><body></mujoco>").unwrap();
    let bad_toml = dir.path().join("ctx.toml");
    std::fs::write(&bad_toml, "env = \"swimmer\"\n[[dynamics]]\nname = 1\n").unwrap();
    let other_model =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/mjcf/half_cheetah.xml");
    let cases: Vec<(Vec<String>, &str)> = vec![
        (
            vec!["rollout".into(), "--env".into(), "hopper".into()],
            "unknown environment `hopper`",
        ),
        (
            vec![
                "rollout".into(),
                "--env".into(),
                "swimmer".into(),
                "--context".into(),
                "swimmer/none/forward".into(),
            ],
            "valid contexts",
        ),
        (
            vec![
                "rollout".into(),
                "--env".into(),
                "swimmer".into(),
                "--mjcf".into(),
                bad_xml.display().to_string(),
            ],
            "MuJoCo could not load",
        ),
        (
            vec![
                "rollout".into(),
                "--env".into(),
                "swimmer".into(),
                "--mjcf".into(),
                "/no/such.xml".into(),
            ],
            "does not exist",
        ),
        (
            vec![
                "envs".into(),
                "--contexts".into(),
                bad_toml.display().to_string(),
            ],
            "ctx.toml",
        ),
        (
            vec![
                "rollout".into(),
                "--env".into(),
                "swimmer".into(),
                "--mjcf".into(),
                other_model.display().to_string(),
            ],
            "does not fit swimmer",
        ),
    ];
    for (args, needle) in cases {
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let (code, _, err) = run(&args);
        assert_eq!(code, 2, "{args:?}: {err}");
        assert!(
            err.starts_with("error: ") && err.contains(needle),
            "{args:?}: {err}"
        );
        assert!(!err.contains("panicked"), "{err}");
    }
}

#[test]
fn check_env_fails_on_malformed_files() {
    let dir = tempfile::tempdir().unwrap();
    let junk = dir.path().join("junk.npz");
    std::fs::write(&junk, b"PK\x03\x04 not really").unwrap();
    let (code, out, _) = run(&["check-env", junk.to_str().unwrap()]);
    assert_eq!(code, 1);
    assert!(out.contains("ERROR") && out.contains("junk.npz"), "{out}");
    let reference = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../shared/reference/gymnasium-v5/HalfCheetah-v5_seed0.npz");
    if reference.is_file() {
        let (code, out, _) = run(&["check-env", reference.to_str().unwrap()]);
        assert_eq!(code, 0, "{out}");
        assert!(out.contains(" ok"), "{out}");
        // Tolerance below the float32 ctrl-cost rounding of Ant: the verdict must flip.
        let ant = reference.with_file_name("Ant-v5_seed0.npz");
        let (code, out, _) = run(&["check-env", "--tol", "1e-12", ant.to_str().unwrap()]);
        assert_eq!(code, 1, "{out}");
        assert!(out.contains("FAIL"), "{out}");
    } else {
        contrairl_gpu::engine::testing::skip("../shared/reference is absent");
    }
}
