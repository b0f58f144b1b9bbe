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
