//! The training loop: AdamW with the Diffusion Policy settings, cosine LR with warmup, EMA.

use std::time::Instant;

use burn::optim::{AdamWConfig, GradientsParams};
use indicatif::{ProgressBar, ProgressStyle};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use sp_diffusion::{EmaConfig, EmaModel};
use sp_policy::{LowDimPolicy, PolicyError};

use crate::{CosineWithWarmup, SyntheticTrajectories};

/// Optimiser and loop settings; defaults are Diffusion Policy's (DESIGN.md 4.3).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FitConfig {
    pub steps: usize,
    pub batch_size: usize,
    pub lr: f64,
    pub warmup_steps: usize,
    pub betas: (f32, f32),
    pub weight_decay: f32,
    pub epsilon: f32,
    pub ema: EmaConfig,
    pub seed: u64,
}

impl Default for FitConfig {
    fn default() -> Self {
        Self {
            steps: 1000,
            batch_size: 64,
            lr: 1e-4,
            warmup_steps: 500,
            betas: (0.95, 0.999),
            weight_decay: 1e-6,
            epsilon: 1e-8,
            ema: EmaConfig::default(),
            seed: 0,
        }
    }
}

/// What a run measured.
#[derive(Debug, Clone, Serialize)]
pub struct FitReport {
    /// Loss of every step.
    pub losses: Vec<f32>,
    pub wall_secs: f64,
    pub samples_per_sec: f64,
}

/// Trains `policy` (built on an autodiff device) on `data`; returns the trained weights, their
/// EMA (on the plain device) and the loss curve. `progress` shows rate and ETA when given.
pub fn fit_low_dim(
    mut policy: LowDimPolicy,
    data: &SyntheticTrajectories,
    config: &FitConfig,
    progress: Option<&ProgressBar>,
) -> Result<(LowDimPolicy, EmaModel<LowDimPolicy>, FitReport), PolicyError> {
    let device = policy.unet.final_conv.weight.val().device();
    let mut optimizer = AdamWConfig::new()
        .with_beta_1(config.betas.0)
        .with_beta_2(config.betas.1)
        .with_epsilon(config.epsilon)
        .with_weight_decay(config.weight_decay)
        .init();
    let schedule = CosineWithWarmup {
        base_lr: config.lr,
        warmup_steps: config.warmup_steps,
        total_steps: config.steps,
    };
    let mut ema = EmaModel::new(&policy, config.ema);
    let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
    if let Some(bar) = progress {
        bar.set_length(config.steps as u64);
        bar.set_style(
            ProgressStyle::with_template("{msg} [{bar:30}] {pos}/{len} steps {per_sec} eta {eta}")
                .unwrap_or_else(|_| ProgressStyle::default_bar()),
        );
    }
    let start = Instant::now();
    let mut losses = Vec::with_capacity(config.steps);
    for step in 0..config.steps {
        let indices: Vec<usize> = (0..config.batch_size)
            .map(|_| rng.random_range(0..data.len()))
            .collect();
        let (obs, actions) = data.batch(&indices, &device);
        let loss = policy.loss(obs, actions, &mut rng)?;
        let value = loss.clone().into_scalar::<f32>();
        if !value.is_finite() {
            return Err(PolicyError::Data {
                field: "loss".into(),
                reason: format!("became {value} at step {step}"),
            });
        }
        let grads = GradientsParams::from_grads(loss.backward(), &policy);
        policy = optimizer.step(schedule.lr(step), policy, grads);
        ema.update(&policy);
        losses.push(value);
        if let Some(bar) = progress {
            bar.set_message(format!("loss {value:.4}"));
            bar.inc(1);
        }
    }
    let wall_secs = start.elapsed().as_secs_f64();
    let report = FitReport {
        samples_per_sec: (config.steps * config.batch_size) as f64 / wall_secs.max(1e-9),
        losses,
        wall_secs,
    };
    Ok((policy, ema, report))
}
