//! Build script of the extension module: an rpath to libmujoco, which the main crate links
//! but whose rpath does not reach dependents.
//!
//! Two entries: `$ORIGIN/../mujoco`, the `mujoco` wheel's folder beside this package in the
//! same site-packages (the wheel the package requires, so an installed wheel finds its
//! library wherever the environment lives), then the folder the build linked against
//! (`DEP_MUJOCO_LIB_DIR`, from the main crate's build script), for a build used in place.

fn main() {
    println!("cargo:rerun-if-env-changed=DEP_MUJOCO_LIB_DIR");
    println!("cargo:rustc-link-arg=-Wl,-rpath,$ORIGIN/../mujoco");
    if let Ok(dir) = std::env::var("DEP_MUJOCO_LIB_DIR") {
        println!("cargo:rustc-link-arg=-Wl,-rpath,{dir}");
    }
}
