//! The PyTorch peer: a Python interpreter with torch and the folder of `bench/*.py`. The folder
//! is given (`--peer-dir`) or found: `bench/` in the first ancestor of the executable that has
//! one (a build inside the repository), `share/stereopolicy/bench` beside an installed binary's
//! `bin/`, or `bench/` in the current folder (a repository checkout).

use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, ChildStdout, Command, Stdio};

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

/// The peer in interleaved mode (`--interleaved`): it builds and warms up what it measures,
/// prints `{"ready": ...}`, then times one round per `round` line on its stdin and prints that
/// round's samples as one JSON line; `done` makes it print its build and results and exit. Our
/// side alternates these rounds with its own, so that load hits both alike.
pub struct RoundPeer {
    child: Child,
    stdin: ChildStdin,
    stdout: BufReader<ChildStdout>,
}

impl RoundPeer {
    /// Starts `<dir>/<script> args` and waits until it is ready.
    pub fn start(peer: &Peer, script: &str, args: &[String]) -> anyhow::Result<Self> {
        let script = peer.dir.join(script);
        let mut child = Command::new(&peer.python)
            .arg(&script)
            .args(args)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .spawn()
            .with_context(|| format!("running {} {}", peer.python.display(), script.display()))?;
        let stdin = child.stdin.take().context("the peer's stdin")?;
        let stdout = BufReader::new(child.stdout.take().context("the peer's stdout")?);
        let mut peer = Self { child, stdin, stdout };
        peer.read_json()
            .context("waiting for the PyTorch peer to build what it measures")?;
        Ok(peer)
    }

    /// The next JSON line the peer prints (its other output goes to stderr).
    fn read_json(&mut self) -> anyhow::Result<Value> {
        let mut line = String::new();
        if self.stdout.read_line(&mut line)? == 0 {
            let status = self.child.wait()?;
            bail!("the PyTorch peer exited ({status}) before answering");
        }
        serde_json::from_str(line.trim())
            .with_context(|| format!("parsing the PyTorch peer's line `{}`", line.trim()))
    }

    fn command(&mut self, command: &str) -> anyhow::Result<Value> {
        writeln!(self.stdin, "{command}")?;
        self.stdin.flush()?;
        self.read_json()
    }

    /// One round; its reply.
    pub fn round(&mut self) -> anyhow::Result<Value> {
        self.command("round")
    }

    /// Its build (torch version, threads, MKL / oneDNN, `torch.__config__.show()`) and what it
    /// reports at the end; the peer exits.
    pub fn finish(mut self) -> anyhow::Result<Value> {
        let info = self.command("done")?;
        self.child.wait()?;
        Ok(info)
    }
}

/// The peer's round reply `{"samples_ms": {key: [ms, ...]}}` added to `samples` by key.
pub fn add_samples(
    reply: &Value,
    samples: &mut std::collections::BTreeMap<String, Vec<f64>>,
) -> anyhow::Result<()> {
    let Some(rows) = reply["samples_ms"].as_object() else {
        bail!("the PyTorch peer's round reply has no samples_ms: {reply}");
    };
    for (key, values) in rows {
        let values = values.as_array().into_iter().flatten().filter_map(Value::as_f64);
        samples.entry(key.clone()).or_default().extend(values);
    }
    Ok(())
}

/// `rounds` rounds of ours and the peer's, alternating who goes first (the peer in even
/// rounds), so that load on the machine hits both sides alike: `ours(round)` times our side,
/// `theirs(peer)` one round of the peer's.
pub fn interleave(
    rounds: usize,
    mut peer: Option<&mut RoundPeer>,
    mut ours: impl FnMut(usize) -> anyhow::Result<()>,
    mut theirs: impl FnMut(&mut RoundPeer) -> anyhow::Result<()>,
) -> anyhow::Result<()> {
    for round in 0..rounds {
        let peer_first = round % 2 == 0;
        if peer_first && let Some(peer) = peer.as_deref_mut() {
            theirs(peer)?;
        }
        ours(round)?;
        if !peer_first && let Some(peer) = peer.as_deref_mut() {
            theirs(peer)?;
        }
    }
    Ok(())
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
