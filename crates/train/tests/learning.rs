//! The diffusion head learns: on one synthetic reaching trajectory (24 training windows) a small
//! epsilon-predicting policy's denoising loss falls at least 10x, and chunks sampled by the
//! full DDPM-100 reverse process land within 0.05 (mean absolute error, normalised units) of
//! the expert's, for the trained weights and for their EMA (which lags on a run this short:
//! decay 0.997 at the end).
#![allow(clippy::unwrap_used)] // a failing unwrap is a failing test

use burn::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use sp_policy::{DiffusionPolicy, LinearNormalizer, TrainingConfig};
use sp_train::synthetic::{ACTION_DIM, OBS_DIM, policy_config};
use sp_train::{BatchSource, FitConfig, FitHooks, SyntheticTrajectories, fit};

#[test]
fn loss_falls_and_samples_match_the_data() {
    let device = Device::flex();
    device.seed(0); // initial weights
    let data = SyntheticTrajectories::generate(1, 24, 2, 16, 7);
    let obs_norm = LinearNormalizer::fit("obs", data.obs_rows(), OBS_DIM, &[]).unwrap();
    let act_norm = LinearNormalizer::fit("action", data.action_rows(), ACTION_DIM, &[]).unwrap();
    let training = TrainingConfig {
        steps: 2500,
        batch_size: 32,
        lr: 2e-3,
        warmup_steps: 50,
        ..TrainingConfig::diffusion_policy()
    };
    let config = policy_config(vec![16, 32], training);
    let policy =
        DiffusionPolicy::new(config, obs_norm, act_norm.clone(), &device.clone().autodiff()).unwrap();
    let fit_config = FitConfig::default();
    let (trained, ema, report) = fit(policy, &data, &fit_config, FitHooks::default()).unwrap();
    let mean = |s: &[f32]| s.iter().sum::<f32>() / s.len() as f32;
    let (first, last) = (
        mean(&report.losses[1..11]),
        mean(&report.losses[report.losses.len() - 50..]),
    );
    eprintln!(
        "loss {first:.4} -> {last:.4} ({:.1}x), {:.0} samples/s",
        first / last,
        report.samples_per_sec
    );
    assert!(
        first / last >= 10.0,
        "loss fell only {:.1}x ({first} -> {last})",
        first / last
    );

    let indices: Vec<usize> = (0..data.len()).collect();
    let (obs, actions) = data.batch(&indices, &device);
    let error = |policy: &DiffusionPolicy| {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let sampled = policy.sample(&obs, &mut rng).unwrap();
        (act_norm.normalize(sampled) - act_norm.normalize(actions.clone()))
            .abs()
            .mean()
            .into_scalar::<f32>()
    };
    let (trained_err, ema_err) = (error(&trained.valid()), error(ema.model()));
    eprintln!("sampled chunk mean abs error (normalised): trained {trained_err:.4}, EMA {ema_err:.4}");
    assert!(
        trained_err < 0.05,
        "trained weights sample {trained_err} from the data"
    );
    assert!(ema_err < 0.05, "EMA weights sample {ema_err} from the data");
}
