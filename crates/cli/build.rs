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
    // `<sha>-dirty` when tracked files differ from the commit. The script reruns after a
    // commit, a checkout or staging files, and after any edit under crates/ (a directory is
    // scanned whole), so a binary built from edited sources never claims the clean commit.
    let commit = git(&["describe", "--always", "--dirty", "--abbrev=40", "--match=NONE"])
        .unwrap_or_else(|| "unknown".into());
    println!("cargo:rustc-env=STEREOPOLICY_COMMIT={commit}");
    if let Some(git_dir) = git(&["rev-parse", "--absolute-git-dir"]) {
        // HEAD names the branch; logs/HEAD grows with every commit and checkout; the index
        // changes when files are staged.
        for file in ["HEAD", "logs/HEAD", "index"] {
            println!("cargo:rerun-if-changed={git_dir}/{file}");
        }
    }
    let manifest = std::env::var("CARGO_MANIFEST_DIR").unwrap_or_default();
    println!("cargo:rerun-if-changed={manifest}/..");
}
