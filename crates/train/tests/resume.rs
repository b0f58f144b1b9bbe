//! A run stopped at any checkpoint and resumed continues exactly: the resumed loss curve equals
//! the uninterrupted one step for step (same data order, noise, learning rate, optimizer
//! moments and EMA), and a checkpoint of another configuration is refused.
#![allow(clippy::unwrap_used)] // a failing unwrap is a failing test

use burn::prelude::*;
use sp_policy::{DiffusionPolicy, LinearNormalizer, TrainingConfig};
use sp_train::synthetic::{ACTION_DIM, OBS_DIM, policy_config};
use sp_train::{Checkpointing, FitConfig, FitHooks, SyntheticTrajectories, fit};

/// The tests run one at a time: seeding the device's RNG for the initial weights must not
/// interleave with the other test's draws.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn policy(down: usize) -> DiffusionPolicy {
    let device = Device::flex().autodiff();
    device.seed(0);
    let training = TrainingConfig {
        steps: 24,
        batch_size: 8,
        lr: 1e-3,
        warmup_steps: 4,
        ..TrainingConfig::diffusion_policy()
    };
    let config = policy_config(vec![down, 2 * down], training);
    DiffusionPolicy::new(
        config,
        LinearNormalizer::identity(OBS_DIM),
        LinearNormalizer::identity(ACTION_DIM),
        &device,
    )
    .unwrap()
}

fn config() -> FitConfig {
    FitConfig::default()
}

fn with_workers(workers: usize) -> FitConfig {
    FitConfig { workers, ..config() }
}

fn hooks(checkpoints: &Checkpointing) -> FitHooks<'_> {
    FitHooks {
        checkpoints: Some(checkpoints),
        ..FitHooks::default()
    }
}

/// Every parameter's values as bits, in visiting order.
fn weights(policy: &DiffusionPolicy) -> Vec<u32> {
    use burn::module::{Module, ModuleVisitor, Param};
    struct Bits(Vec<u32>);
    impl ModuleVisitor for Bits {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            let values = param.val().into_data().try_to_vec::<f32>().unwrap();
            self.0.extend(values.iter().map(|v| v.to_bits()));
        }
    }
    let mut bits = Bits(Vec::new());
    policy.visit(&mut bits);
    bits.0
}

fn tmp(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("sp-resume-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

#[test]
fn a_resumed_run_continues_the_loss_curve_exactly() {
    resumes_exactly(1);
}

#[test]
fn a_resumed_data_parallel_run_continues_the_loss_curve_exactly() {
    resumes_exactly(2);
}

fn resumes_exactly(workers: usize) {
    let _serial = SERIAL.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
    let data = SyntheticTrajectories::generate(2, 24, 2, 16, 3);
    let (_, straight_ema, straight) =
        fit(policy(16), &data, &with_workers(workers), FitHooks::default()).unwrap();

    let dir = tmp(&format!("exact-{workers}"));
    let checkpoints = Checkpointing {
        dir: dir.clone(),
        every: 5,
        resume: true,
    };
    // "Killed" after step 13: the last checkpoint is step 10.
    let first = FitConfig {
        stop_at: Some(13),
        ..with_workers(workers)
    };
    let (_, _, killed) = fit(policy(16), &data, &first, hooks(&checkpoints)).unwrap();
    assert_eq!(killed.losses.len(), 13);
    let resume = with_workers(workers);
    let (_, ema, resumed) = fit(policy(16), &data, &resume, hooks(&checkpoints)).unwrap();
    assert_eq!(resumed.resumed_from, 10);
    assert_eq!(resumed.losses.len(), 24);
    // Bit for bit: the loss of every step, and the EMA weights that are evaluated and served.
    for (step, (a, b)) in straight.losses.iter().zip(&resumed.losses).enumerate() {
        assert_eq!(a.to_bits(), b.to_bits(), "step {step}: straight {a}, resumed {b}");
    }
    assert_eq!(ema.optimization_step(), 24);
    assert_eq!(weights(straight_ema.model()), weights(ema.model()), "EMA weights");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_checkpoint_of_another_configuration_is_refused() {
    let _serial = SERIAL.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
    let data = SyntheticTrajectories::generate(2, 24, 2, 16, 3);
    let dir = tmp("other");
    let checkpoints = Checkpointing {
        dir: dir.clone(),
        every: 5,
        resume: true,
    };
    let short = FitConfig {
        stop_at: Some(5),
        ..config()
    };
    fit(policy(16), &data, &short, hooks(&checkpoints)).unwrap();
    let err = fit(policy(8), &data, &config(), hooks(&checkpoints))
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("policy.json") && err.contains("another policy configuration"),
        "{err}"
    );
    // Another warmup or seed: the state names the setting.
    let longer_warmup = |warmup| {
        let mut p = policy(16);
        let mut config = p.config().clone();
        config.training.warmup_steps = warmup;
        p = DiffusionPolicy::new(
            config,
            LinearNormalizer::identity(OBS_DIM),
            LinearNormalizer::identity(ACTION_DIM),
            &Device::flex().autodiff(),
        )
        .unwrap();
        p
    };
    let err = fit(longer_warmup(9), &data, &config(), hooks(&checkpoints))
        .unwrap_err()
        .to_string();
    assert!(err.contains("training.warmup_steps (saved 4, now 9)"), "{err}");
    let other_seed = FitConfig { seed: 5, ..config() };
    let err = fit(policy(16), &data, &other_seed, hooks(&checkpoints))
        .unwrap_err()
        .to_string();
    assert!(err.contains("seed (saved 0, now 5)"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}
