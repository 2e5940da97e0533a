//! `contrairl-gpu render`, headless (MuJoCo's renderer on Mesa's EGL): a tiny run's policy
//! rendered with and without its learned-reward strip — the GIF has one frame per rendered
//! step, the frames show the scene (not blank, not all alike), the strip is drawn under them,
//! the CSV holds one row per step with the learned reward the summary line adds up; bad
//! input is one `error:` line.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use contrairl_gpu::engine::CpuBackend;
use contrairl_gpu::irl::method::Method;
use contrairl_gpu::irl::run::{train_new, Quiet};

use crate::common::{config, spec, tiny, BIN};

fn render(args: &[&str]) -> Output {
    Command::new(BIN).arg("render").args(args).output().unwrap()
}

/// Frames of a GIF as RGB, with their size.
fn gif_frames(path: &Path) -> (usize, usize, Vec<Vec<[u8; 3]>>) {
    let mut opts = gif::DecodeOptions::new();
    opts.set_color_output(gif::ColorOutput::RGBA);
    let mut d = opts.read_info(std::fs::File::open(path).unwrap()).unwrap();
    let (w, h) = (d.width() as usize, d.height() as usize);
    let mut frames = Vec::new();
    while let Some(f) = d.read_next_frame().unwrap() {
        assert_eq!((f.width as usize, f.height as usize), (w, h), "full frames");
        frames.push(
            f.buffer
                .chunks_exact(4)
                .map(|p| [p[0], p[1], p[2]])
                .collect(),
        );
    }
    (w, h, frames)
}

fn distinct(px: &[[u8; 3]]) -> usize {
    px.iter().collect::<std::collections::HashSet<_>>().len()
}

#[test]
fn a_policy_renders_to_frames_with_its_reward_strip() {
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("run");
    train_new(
        &CpuBackend::new(),
        &run,
        &spec(Method::Contrairl),
        &config(&tiny("epochs = 1\nscore_epochs = 1\n")),
        &mut Quiet,
    )
    .unwrap();
    // the first context's policy of the run
    let policies = run.join("checkpoints/policies");
    let dynamics = std::fs::read_dir(&policies)
        .unwrap()
        .next()
        .unwrap()
        .unwrap();
    let file: PathBuf = std::fs::read_dir(dynamics.path())
        .unwrap()
        .next()
        .unwrap()
        .unwrap()
        .path();
    let goal = file.file_name().unwrap().to_str().unwrap();
    let context = format!(
        "{}/{}",
        dynamics.file_name().to_str().unwrap(),
        goal.trim_end_matches(".policy.safetensors")
    );
    let out = tmp.path().join("v.gif");
    let (p, o, r) = (
        file.to_str().unwrap(),
        out.to_str().unwrap(),
        run.to_str().unwrap(),
    );
    let size = ["--width", "160", "--height", "120"];
    let o1 = render(
        &[
            "--policy",
            p,
            "--context",
            &context,
            "--run",
            r,
            "--steps",
            "24",
            "--every",
            "2",
            "--out",
            o,
        ]
        .iter()
        .chain(&size)
        .copied()
        .collect::<Vec<_>>(),
    );
    let stdout = String::from_utf8_lossy(&o1.stdout).to_string();
    assert!(
        o1.status.success(),
        "{}",
        String::from_utf8_lossy(&o1.stderr)
    );
    assert!(
        stdout.contains("24 steps") && stdout.contains("12 frames 160×192"),
        "{stdout}"
    );

    let (w, h, frames) = gif_frames(&out);
    assert_eq!((w, h), (160, 120 + 72), "the frame and the strip under it");
    assert_eq!(frames.len(), 12, "every second of 24 steps");
    for (k, f) in frames.iter().enumerate() {
        let (scene, strip) = f.split_at(w * 120);
        assert!(
            distinct(scene) > 30,
            "frame {k}: {} colours, blank?",
            distinct(scene)
        );
        // the strip: mostly white, a red cursor at the frame's step on every frame
        let white = strip.iter().filter(|p| **p == [255, 255, 255]).count();
        assert!(white > strip.len() / 2, "frame {k}: strip not white");
        let red = strip
            .iter()
            .filter(|p| p[0] as i32 > p[2] as i32 + 80 && p[0] as i32 > p[1] as i32 + 80)
            .count();
        assert!(
            red > 20,
            "frame {k}: no cursor in the strip ({red} red pixels)"
        );
    }
    // by the last frame the reward curve so far (blue) runs across the strip
    let blue = frames[11][w * 120..]
        .iter()
        .filter(|p| p[2] as i32 > p[0] as i32 + 60)
        .count();
    assert!(blue > 60, "no curve in the last strip ({blue} blue pixels)");
    assert_ne!(frames[0], frames[11], "the scene moves");

    // one CSV row per step; the learned return of the summary is their sum
    let csv = std::fs::read_to_string(tmp.path().join("v.gif.csv")).unwrap();
    let rows: Vec<Vec<&str>> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect())
        .collect();
    assert_eq!(rows.len(), 24, "{csv}");
    let learned: Vec<f64> = rows.iter().map(|r| r[3].parse().unwrap()).collect();
    assert!(learned.iter().all(|v| v.is_finite()));
    let frames_listed = rows.iter().filter(|r| !r[4].is_empty()).count();
    assert_eq!(frames_listed, 12);
    let sum: f64 = learned.iter().sum();
    assert!(
        stdout.contains(&format!("learned return {sum:.2}")),
        "{stdout} vs {sum}"
    );

    // without a run: frames only
    let bare = tmp.path().join("bare.gif");
    let o2 = render(
        &[
            "--policy",
            p,
            "--context",
            &context,
            "--steps",
            "3",
            "--out",
            bare.to_str().unwrap(),
        ]
        .iter()
        .chain(&size)
        .copied()
        .collect::<Vec<_>>(),
    );
    assert!(
        o2.status.success(),
        "{}",
        String::from_utf8_lossy(&o2.stderr)
    );
    let (w, h, frames) = gif_frames(&bare);
    assert_eq!((w, h, frames.len()), (160, 120, 3));

    // bad input: one error line each
    for (args, want) in [
        (vec!["--out", "x.avi"], "unknown video format `avi`"),
        (
            vec!["--out", o, "--width", "5000"],
            "does not fit the model's offscreen buffer",
        ),
        (vec!["--out", o, "--steps", "0"], "at least 1"),
    ] {
        let mut a = vec!["--policy", p, "--context", &context];
        a.extend(args);
        let e = render(&a);
        let err = String::from_utf8_lossy(&e.stderr).to_string();
        assert!(
            !e.status.success() && err.contains(want),
            "wanted `{want}`: {err}"
        );
        assert_eq!(
            err.lines().filter(|l| !l.trim().is_empty()).count(),
            1,
            "{err}"
        );
    }
    let e = render(&["--policy", p, "--context", "no/such", "--out", o]);
    assert!(String::from_utf8_lossy(&e.stderr).contains("no/such"));
}
