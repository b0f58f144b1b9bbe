//! `train` survives being killed: a run SIGKILLed at random moments (checkpoint writes among
//! them, with a checkpoint every step) and resumed each time ends with the same EMA weights, byte
//! for byte, as the same run left alone; every resume continues from a complete state.
#![allow(clippy::unwrap_used)] // a failing unwrap is a failing test

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

mod common;

const STEPS: &str = "30";

fn train(data: &Path, out: &Path, resume: bool) -> Command {
    let mut command = Command::new(env!("CARGO_BIN_EXE_stereopolicy"));
    command
        .args([
            "train",
            "--variant",
            "rgb",
            "--steps",
            STEPS,
            "--batch-size",
            "8",
            "--workers",
            "2",
        ])
        .args(["--checkpoint-every", "1", "--dataset"])
        .arg(data)
        .arg("--out")
        .arg(out)
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    if resume {
        command.arg("--resume");
    }
    command
}

#[test]
fn a_run_killed_at_random_moments_ends_as_the_uninterrupted_run() {
    let dir = common::collected("kill", 4);
    let data = dir.join("data");
    let straight = train(&data, &dir.join("straight"), false).output().unwrap();
    assert!(
        straight.status.success(),
        "{}",
        String::from_utf8_lossy(&straight.stderr)
    );

    let out = dir.join("killed");
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let (mut kills, mut finished) = (0, false);
    let started = Instant::now();
    while !finished {
        assert!(
            started.elapsed() < Duration::from_secs(600),
            "{kills} kills, still not finished"
        );
        let mut child = train(&data, &out, kills > 0).spawn().unwrap();
        // Anywhere from start-up to the middle of the run's steps.
        std::thread::sleep(Duration::from_millis(rng.random_range(200..2500)));
        match child.try_wait().unwrap() {
            Some(status) => {
                let stderr = std::io::read_to_string(child.stderr.take().unwrap()).unwrap();
                assert!(status.success(), "a resume failed: {stderr}");
                finished = true;
            }
            None => {
                child.kill().unwrap();
                child.wait().unwrap();
                kills += 1;
            }
        }
        if kills >= 8 && !finished {
            // Enough kills: let the last resume run to the end.
            let last = train(&data, &out, true).output().unwrap();
            assert!(last.status.success(), "{}", String::from_utf8_lossy(&last.stderr));
            finished = true;
        }
    }
    eprintln!("train survived {kills} kills");
    assert!(
        kills >= 3,
        "only {kills} kills landed; the run was too fast to test"
    );
    // Every tensor's bytes (the files' JSON headers may order their metadata differently).
    let weights = |run: &str| {
        let bytes = std::fs::read(dir.join(run).join("checkpoint/weights.safetensors")).unwrap();
        let tensors = safetensors::SafeTensors::deserialize(&bytes).unwrap();
        let mut all: Vec<(String, Vec<u8>)> = tensors
            .tensors()
            .into_iter()
            .map(|(name, view)| (name, view.data().to_vec()))
            .collect();
        all.sort();
        all
    };
    let (straight, killed) = (weights("straight"), weights("killed"));
    assert_eq!(straight.len(), killed.len());
    assert!(straight == killed, "the killed run's EMA weights differ");
    let losses = |run: &str| std::fs::read_to_string(dir.join(run).join("metrics.jsonl")).unwrap();
    assert_eq!(losses("straight"), losses("killed"));
    let _ = std::fs::remove_dir_all(&dir);
}
