//! For build scripts of crates whose binaries or tests link MuJoCo: adds an rpath to the folder
//! in `MUJOCO_DYNAMIC_LINK_DIR` (set by .cargo/config.toml to .mujoco/lib) so that no
//! environment variable is needed at run time, and fails the build with the fix when the
//! library is not there.

use std::path::Path;

/// Call from `build.rs`.
pub fn rpath() {
    println!("cargo:rerun-if-env-changed=MUJOCO_DYNAMIC_LINK_DIR");
    let Ok(dir) = std::env::var("MUJOCO_DYNAMIC_LINK_DIR") else {
        panic!(
            "MUJOCO_DYNAMIC_LINK_DIR is not set; build from the workspace (its .cargo/config.toml sets it)"
        );
    };
    let lib = Path::new(&dir).join("libmujoco.so");
    println!("cargo:rerun-if-changed={}", lib.display());
    if !lib.exists() {
        panic!(
            "MuJoCo is not installed at {}: run tools/setup_mujoco.sh (it fetches mujoco==3.17.0 from PyPI)",
            lib.display()
        );
    }
    println!("cargo:rustc-link-arg=-Wl,-rpath,{dir}");
}
