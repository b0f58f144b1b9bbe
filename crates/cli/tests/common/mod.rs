//! What the binary's integration tests share.
#![allow(clippy::unwrap_used, dead_code)] // test support; not every test uses every helper

use std::process::Command;

/// A fresh folder holding `dir/data`, a `reach` dataset of `episodes` expert episodes.
pub fn collected(name: &str, episodes: usize) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("sp-demo-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let collect = Command::new(env!("CARGO_BIN_EXE_stereopolicy"))
        .args(["collect", "--episodes", &episodes.to_string(), "--out"])
        .arg(dir.join("data"))
        .output()
        .unwrap();
    assert!(
        collect.status.success(),
        "{}",
        String::from_utf8_lossy(&collect.stderr)
    );
    dir
}

/// Trains a `variant` policy for 2 steps of batch 2 on `data` into `out` (its checkpoint at
/// `out/checkpoint`): a policy that exists, for tests of what comes after training.
pub fn trained(variant: &str, data: &std::path::Path, out: &std::path::Path) {
    let train = Command::new(env!("CARGO_BIN_EXE_stereopolicy"))
        .args([
            "train",
            "--variant",
            variant,
            "--steps",
            "2",
            "--batch-size",
            "2",
            "--dataset",
        ])
        .arg(data)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap();
    assert!(
        train.status.success(),
        "{}",
        String::from_utf8_lossy(&train.stderr)
    );
}
