//! The PyTorch peer: a Python interpreter with torch and the folder of `bench/*.py`. The folder
//! is given (`--peer-dir`) or found: `bench/` in the first ancestor of the executable that has
//! one (a build inside the repository), `share/stereopolicy/bench` beside an installed binary's
//! `bin/`, or `bench/` in the current folder (a repository checkout).

use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::{Context, bail};
use serde_json::Value;

/// The script every bench but `unet` runs.
pub const POLICY_SCRIPT: &str = "policy_pytorch.py";

#[derive(Debug, Clone)]
pub struct Peer {
    pub python: PathBuf,
    pub dir: PathBuf,
}

impl Peer {
    /// `python` with the scripts in `dir`, or in the folder found from the executable.
    pub fn new(python: PathBuf, dir: Option<PathBuf>) -> anyhow::Result<Self> {
        let dir = match dir {
            Some(dir) => dir,
            None => find_scripts()?,
        };
        if !dir.join(POLICY_SCRIPT).exists() {
            bail!(
                "{} has no {POLICY_SCRIPT}; give the folder of the PyTorch peer with --peer-dir",
                dir.display()
            );
        }
        Ok(Self { python, dir })
    }

    /// Runs `<dir>/<script>` with `args` and parses the JSON object on its last output line.
    pub fn run(&self, script: &str, args: &[String]) -> anyhow::Result<Value> {
        let script = self.dir.join(script);
        let output = Command::new(&self.python)
            .arg(&script)
            .args(args)
            .output()
            .with_context(|| format!("running {} {}", self.python.display(), script.display()))?;
        if !output.status.success() {
            bail!(
                "{} failed: {}",
                script.display(),
                String::from_utf8_lossy(&output.stderr)
            );
        }
        let stdout = String::from_utf8_lossy(&output.stdout);
        let last = stdout.lines().last().unwrap_or_default();
        serde_json::from_str(last).with_context(|| format!("parsing the PyTorch bench output `{last}`"))
    }
}

/// Arguments as the peer's command line takes them.
pub fn args<const N: usize>(values: [&dyn std::fmt::Display; N]) -> Vec<String> {
    values.iter().map(|v| v.to_string()).collect()
}

/// The peer's flags for the shape of a training bench: `--preset`, `--batch-size`,
/// `--image-size H W`, `--repeats` and `--device`.
pub fn training_shape(
    preset: &str,
    batch: usize,
    size: [usize; 2],
    repeats: usize,
    device: &str,
) -> Vec<String> {
    args([
        &"--preset",
        &preset,
        &"--batch-size",
        &batch,
        &"--image-size",
        &size[0],
        &size[1],
        &"--repeats",
        &repeats,
        &"--device",
        &device,
    ])
}

fn find_scripts() -> anyhow::Result<PathBuf> {
    let exe = std::env::current_exe().context("locating this executable")?;
    let beside_exe = exe
        .ancestors()
        .skip(1)
        .flat_map(|dir: &Path| [dir.join("bench"), dir.join("share/stereopolicy/bench")]);
    let found = beside_exe
        .chain(std::iter::once(PathBuf::from("bench")))
        .find(|dir| dir.join(POLICY_SCRIPT).exists());
    found.with_context(|| {
        format!(
            "no bench/{POLICY_SCRIPT} above {} or in the current folder; give the folder of the \
             PyTorch peer with --peer-dir",
            exe.display()
        )
    })
}
