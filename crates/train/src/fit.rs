//! The training loop: AdamW with the Diffusion Policy settings, cosine LR with warmup, EMA.

use std::time::Instant;

use burn::optim::{AdamWConfig, GradientsParams};
use burn::prelude::*;
use indicatif::{ProgressBar, ProgressStyle};
use rand::RngCore;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use sp_diffusion::{EmaConfig, EmaModel};
use sp_policy::{DiffusionPolicy, ObsBatch, PolicyError};

use crate::CosineWithWarmup;

/// Where training batches come from: any dataset, sampled with the trainer's RNG.
pub trait BatchSource {
    /// Number of training windows.
    fn len(&self) -> usize;

    fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The windows at `indices`: observations and action chunks (B, T, Da) in data units.
    fn batch(&self, indices: &[usize], device: &Device) -> (ObsBatch, Tensor<3>);

    /// A batch of `size` windows drawn uniformly with replacement.
    fn sample_batch(&self, size: usize, rng: &mut dyn RngCore, device: &Device) -> (ObsBatch, Tensor<3>) {
        let indices: Vec<usize> = (0..size).map(|_| rng.random_range(0..self.len())).collect();
        self.batch(&indices, device)
    }
}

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
pub fn fit(
    mut policy: DiffusionPolicy,
    data: &dyn BatchSource,
    config: &FitConfig,
    progress: Option<&ProgressBar>,
) -> Result<(DiffusionPolicy, EmaModel<DiffusionPolicy>, FitReport), PolicyError> {
    if data.is_empty() {
        return Err(PolicyError::Data {
            field: "dataset".into(),
            reason: "has no training windows".into(),
        });
    }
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
        let (obs, actions) = data.sample_batch(config.batch_size, &mut rng, &device);
        let loss = policy.loss(&obs, actions, &mut rng)?;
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
            // Logs and CI transcripts get a line every 10% where no bar is drawn.
            if bar.is_hidden() && (step + 1) % (config.steps / 10).max(1) == 0 {
                let elapsed = start.elapsed().as_secs_f64();
                let rate = (step + 1) as f64 / elapsed.max(1e-9);
                eprintln!(
                    "step {}/{}: loss {value:.4}, {rate:.2} steps/s, eta {:.0} s",
                    step + 1,
                    config.steps,
                    (config.steps - step - 1) as f64 / rate
                );
            }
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
