//! Points binaries and tests of this crate at the MuJoCo library that tools/setup_mujoco.sh
//! unpacked (rpath), and says how to get it when it is missing; records the git commit the
//! binary is built from (`STEREOPOLICY_COMMIT`, "unknown" outside a git checkout), which every
//! run writes into its recipe.
use std::process::Command;

fn git(args: &[&str]) -> Option<String> {
    let output = Command::new("git").args(args).output().ok()?;
    output
        .status
        .success()
        .then(|| String::from_utf8_lossy(&output.stdout).trim().to_string())
}

fn main() {
    sp_mujoco_link::rpath();
    let commit = git(&["rev-parse", "HEAD"]).unwrap_or_else(|| "unknown".into());
    println!("cargo:rustc-env=STEREOPOLICY_COMMIT={commit}");
    if let Some(git_dir) = git(&["rev-parse", "--absolute-git-dir"]) {
        // HEAD names the branch; logs/HEAD grows with every commit and checkout.
        println!("cargo:rerun-if-changed={git_dir}/HEAD");
        println!("cargo:rerun-if-changed={git_dir}/logs/HEAD");
    }
}
