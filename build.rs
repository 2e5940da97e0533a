//! Build script: find MuJoCo 3.17, generate its bindings with bindgen, link it with an rpath.
//!
//! Search order (first hit wins):
//! 1. `MUJOCO_DIR`: a folder holding `include/mujoco/mujoco.h` and `libmujoco.so*`
//!    (the layout of the official `mujoco` Python wheel's package folder is accepted as is);
//! 2. the `mujoco` package of the Python found as `python3` (or `$PYTHON`);
//! 3. a system install (`/usr/local`, `/usr`).
//!
//! A candidate whose header is not version 3.17.x is skipped with a note.
//!
//! With `--features mkl` it also links Intel MKL's single dynamic library `libmkl_rt` from
//! `MKL_DIR` or the PyPI wheel `mkl` of that Python (`scripts/setup.sh --mkl` installs it),
//! with an rpath, the way MuJoCo comes from its wheel.

use std::env;
use std::fs;
use std::path::{Path, PathBuf};
use std::process::Command;

const WANT_MAJOR_MINOR: i64 = 3017; // mjVERSION_HEADER / 1000 for 3.17.x
const INSTALL_HINT: &str = "install it with `python3 -m pip install mujoco==3.17.0` \
(or run `scripts/setup.sh`), or point MUJOCO_DIR at a folder holding include/mujoco/mujoco.h \
and libmujoco.so*";

struct MujocoInstall {
    include_dir: PathBuf,
    lib_file: PathBuf,
    version: i64,
    origin: String,
}

fn main() {
    println!("cargo:rerun-if-env-changed=MUJOCO_DIR");
    println!("cargo:rerun-if-env-changed=PYTHON");
    println!("cargo:rerun-if-changed=build.rs");
    println!("cargo:rustc-env=CONTRAIRL_BUILD_COMMIT={}", build_commit());

    let mut notes = Vec::new();
    let install = find_mujoco(&mut notes).unwrap_or_else(|| {
        let mut msg = String::from("\n\nMuJoCo 3.17 was not found.\n");
        for n in &notes {
            msg.push_str(&format!("  - {n}\n"));
        }
        msg.push_str(&format!("To fix: {INSTALL_HINT}.\n"));
        panic!("{msg}");
    });

    let out_dir = PathBuf::from(env::var("OUT_DIR").unwrap());
    link_mujoco(&install, &out_dir);
    if env::var_os("CARGO_FEATURE_MKL").is_some() {
        link_mkl(&out_dir);
    }
    generate_bindings(&install, &out_dir);
    println!(
        "cargo:rustc-env=CONTRAIRL_MUJOCO_ORIGIN={} ({})",
        install.origin,
        install.lib_file.display()
    );
    println!(
        "cargo:rustc-env=CONTRAIRL_MUJOCO_HEADER_VERSION={}",
        install.version
    );
}

/// The commit this build is made from (`git rev-parse --short=10 HEAD`), `+changes` when the
/// sources differ from it (tracked files under `src/`, `shaders/`, the manifests, this
/// script), `unknown` outside a git checkout. Run directories record it (`provenance.jsonl`).
/// The script reruns when HEAD moves or a source changes, so the stamp follows both.
fn build_commit() -> String {
    let git = |args: &[&str]| -> Option<String> {
        let out = Command::new("git").args(args).output().ok()?;
        out.status
            .success()
            .then(|| String::from_utf8_lossy(&out.stdout).trim().to_string())
    };
    let Some(commit) = git(&["rev-parse", "--short=10", "HEAD"]) else {
        return "unknown".into();
    };
    // HEAD, the branch refs (a folder: cargo watches every file under it, the loose ref a
    // commit writes included) and the packed refs: a commit or checkout moves one of them
    for name in ["HEAD", "refs/heads", "packed-refs"] {
        // a path that does not exist would rerun the script on every build
        match git(&["rev-parse", "--git-path", name]) {
            Some(path) if Path::new(&path).exists() => println!("cargo:rerun-if-changed={path}"),
            _ => {}
        }
    }
    let sources = ["src", "shaders", "Cargo.toml", "Cargo.lock"];
    for s in sources {
        println!("cargo:rerun-if-changed={s}");
    }
    let mut status = vec![
        "status",
        "--porcelain",
        "--untracked-files=no",
        "--",
        "build.rs",
    ];
    status.extend(sources);
    match git(&status) {
        Some(changes) if changes.is_empty() => commit,
        Some(_) => format!("{commit}+changes"),
        None => format!("{commit}+unknown-changes"),
    }
}

fn find_mujoco(notes: &mut Vec<String>) -> Option<MujocoInstall> {
    let mut candidates: Vec<(PathBuf, String)> = Vec::new();
    if let Ok(dir) = env::var("MUJOCO_DIR") {
        candidates.push((PathBuf::from(dir), "MUJOCO_DIR".into()));
    }
    if let Some(dir) = python_mujoco_dir() {
        candidates.push((dir, "Python package `mujoco`".into()));
    } else {
        notes.push(
            "no Python `mujoco` package found (python3 -m pip install mujoco==3.17.0)".into(),
        );
    }
    for sys in ["/usr/local", "/usr"] {
        candidates.push((PathBuf::from(sys), format!("system install under {sys}")));
    }

    for (dir, origin) in candidates {
        let include_dir = dir.join("include");
        let header = include_dir.join("mujoco").join("mujoco.h");
        if !header.is_file() {
            notes.push(format!("{origin}: no {}", header.display()));
            continue;
        }
        let Some(version) = header_version(&header) else {
            notes.push(format!(
                "{origin}: cannot read mjVERSION_HEADER from {}",
                header.display()
            ));
            continue;
        };
        if version / 1000 != WANT_MAJOR_MINOR {
            notes.push(format!(
                "{origin}: header version {version} is not 3.17.x ({})",
                header.display()
            ));
            continue;
        }
        let lib_dirs = [
            dir.clone(),
            dir.join("lib"),
            dir.join("lib/x86_64-linux-gnu"),
        ];
        let lib_file = lib_dirs.iter().find_map(|d| find_lib(d));
        let Some(lib_file) = lib_file else {
            notes.push(format!(
                "{origin}: header found but no libmujoco.so* beside it"
            ));
            continue;
        };
        return Some(MujocoInstall {
            include_dir,
            lib_file,
            version,
            origin,
        });
    }
    None
}

fn python_mujoco_dir() -> Option<PathBuf> {
    let python = env::var("PYTHON").unwrap_or_else(|_| "python3".into());
    // find_spec locates the package without importing it (no numpy needed).
    let out = Command::new(python)
        .args([
            "-c",
            "import importlib.util as u; s = u.find_spec('mujoco'); \
             print(s.submodule_search_locations[0] if s else '')",
        ])
        .output()
        .ok()?;
    let path = String::from_utf8(out.stdout).ok()?.trim().to_string();
    (!path.is_empty()).then(|| PathBuf::from(path))
}

fn header_version(header: &Path) -> Option<i64> {
    let text = fs::read_to_string(header).ok()?;
    text.lines()
        .find_map(|l| l.trim().strip_prefix("#define mjVERSION_HEADER"))
        .and_then(|v| v.trim().parse().ok())
}

/// `libmujoco.so` or a versioned `libmujoco.so.3.17.x` in `dir`.
fn find_lib(dir: &Path) -> Option<PathBuf> {
    let mut found: Vec<PathBuf> = fs::read_dir(dir)
        .ok()?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n == "libmujoco.so" || n.starts_with("libmujoco.so.3.17"))
        })
        .collect();
    found.sort();
    found.pop()
}

fn link_mujoco(install: &MujocoInstall, out_dir: &Path) {
    // The wheel ships only the versioned file; give the linker a `libmujoco.so` to find.
    let link_dir = out_dir.join("mujoco-link");
    fs::create_dir_all(&link_dir).unwrap();
    let link = link_dir.join("libmujoco.so");
    let _ = fs::remove_file(&link);
    std::os::unix::fs::symlink(&install.lib_file, &link).expect("symlink libmujoco.so");
    println!("cargo:rustc-link-search=native={}", link_dir.display());
    println!("cargo:rustc-link-lib=dylib=mujoco");
    let real_dir = install
        .lib_file
        .canonicalize()
        .unwrap_or(install.lib_file.clone())
        .parent()
        .unwrap()
        .to_path_buf();
    // rpath so the binary, tests and benches run without LD_LIBRARY_PATH.
    println!("cargo:rustc-link-arg=-Wl,-rpath,{}", real_dir.display());
    // `links = "mujoco"`: crates that link this library (the Python bindings) read the
    // folder as DEP_MUJOCO_LIB_DIR and set their own rpath, which does not propagate.
    println!("cargo:lib_dir={}", real_dir.display());
}

/// Links `libmkl_rt` (MKL_DIR, else the `mkl` wheel of `$PYTHON`), or stops the build
/// saying how to install it.
fn link_mkl(out_dir: &Path) {
    println!("cargo:rerun-if-env-changed=MKL_DIR");
    let from_dir = env::var("MKL_DIR").ok().and_then(|d| {
        let mut libs: Vec<PathBuf> = fs::read_dir(d)
            .ok()?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| {
                p.file_name()
                    .and_then(|n| n.to_str())
                    .is_some_and(|n| n.starts_with("libmkl_rt.so"))
            })
            .collect();
        libs.sort();
        libs.pop()
    });
    let lib = from_dir.or_else(python_mkl_rt).unwrap_or_else(|| {
        panic!(
            "\n\n--features mkl: libmkl_rt was not found (MKL_DIR unset or without it, no `mkl` \
             wheel for {}).\nTo fix: `scripts/setup.sh --mkl` (pip installs the `mkl` wheel), or \
             point MKL_DIR at a folder holding libmkl_rt.so*, or build without `--features mkl`.\n",
            env::var("PYTHON").unwrap_or_else(|_| "python3".into())
        )
    });
    let link_dir = out_dir.join("mkl-link");
    fs::create_dir_all(&link_dir).unwrap();
    let link = link_dir.join("libmkl_rt.so");
    let _ = fs::remove_file(&link);
    std::os::unix::fs::symlink(&lib, &link).expect("symlink libmkl_rt.so");
    println!("cargo:rustc-link-search=native={}", link_dir.display());
    println!("cargo:rustc-link-lib=dylib=mkl_rt");
    let real = lib.canonicalize().unwrap_or(lib.clone());
    println!(
        "cargo:rustc-link-arg=-Wl,-rpath,{}",
        real.parent().unwrap().display()
    );
    println!("cargo:rustc-env=CONTRAIRL_MKL_LIB={}", real.display());
}

/// The `libmkl_rt.so*` file the `mkl` wheel installed for `$PYTHON`.
fn python_mkl_rt() -> Option<PathBuf> {
    let python = env::var("PYTHON").unwrap_or_else(|_| "python3".into());
    let out = Command::new(python)
        .args([
            "-c",
            "import importlib.metadata as m\n\
             fs = [f for f in (m.files('mkl') or []) if f.name.startswith('libmkl_rt.so')]\n\
             print(sorted(str(f.locate()) for f in fs)[-1] if fs else '')",
        ])
        .output()
        .ok()?;
    let path = String::from_utf8(out.stdout).ok()?.trim().to_string();
    (!path.is_empty()).then(|| PathBuf::from(path))
}

fn generate_bindings(install: &MujocoInstall, out_dir: &Path) {
    let header = install.include_dir.join("mujoco").join("mujoco.h");
    println!("cargo:rerun-if-changed={}", header.display());
    let bindings = bindgen::Builder::default()
        .header(header.to_string_lossy())
        .clang_arg(format!("-I{}", install.include_dir.display()))
        .allowlist_function("mj_.*")
        .allowlist_function("mju_.*")
        // the renderer (`mujoco::render`): scene, camera, options, GL context, read-back
        .allowlist_function(
            "mjv_(defaultScene|makeScene|freeScene|updateScene|defaultCamera|defaultOption)",
        )
        .allowlist_function(
            "mjr_(defaultContext|makeContext|freeContext|setBuffer|render|readPixels)",
        )
        .allowlist_type("mjvScene")
        .allowlist_type("mjvCamera")
        .allowlist_type("mjvOption")
        .allowlist_type("mjvPerturb")
        .allowlist_type("mjrContext")
        .allowlist_type("mjrRect")
        .allowlist_var("mju_user_.*")
        .allowlist_var("mjVERSION_HEADER")
        .allowlist_type("mjModel")
        .allowlist_type("mjData")
        .allowlist_type("mjt.*")
        .rustified_enum("mjtWarning")
        .rustified_enum("mjtObj")
        .derive_default(false)
        .layout_tests(false)
        .generate_comments(false)
        .generate()
        .unwrap_or_else(|e| {
            panic!(
                "bindgen failed on {}: {e}. Is libclang installed (apt-get install libclang-dev)?",
                header.display()
            )
        });
    bindings
        .write_to_file(out_dir.join("mujoco_bindings.rs"))
        .expect("write bindings");
}
