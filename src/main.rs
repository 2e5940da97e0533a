//! `contrairl-gpu` command-line entry point.
fn main() {
    println!("MuJoCo {}", contrairl_gpu::mujoco::library_version_string());
}
