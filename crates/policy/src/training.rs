//! The training recipe a policy preset carries (LeRobot's "training preset" of a policy config):
//! optimiser, learning-rate schedule, EMA, batch size and length. The trainer (`sp-train`) reads
//! it from the policy's config; a recipe file or a flag overrides a field before the policy is
//! built, so the checkpoint records what was actually used.

use serde::{Deserialize, Serialize};
use sp_diffusion::EmaConfig;

use crate::PolicyError;

/// AdamW with a cosine learning-rate schedule after a linear warmup, and an EMA of the weights.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainingConfig {
    /// Optimiser steps of the whole run (the cosine schedule's length).
    pub steps: usize,
    /// B: windows per step.
    pub batch_size: usize,
    /// Peak learning rate, reached after the warmup.
    pub lr: f64,
    pub warmup_steps: usize,
    /// AdamW (beta1, beta2).
    pub betas: [f64; 2],
    pub weight_decay: f64,
    /// AdamW's epsilon, set explicitly: burn's default differs from PyTorch's.
    pub epsilon: f64,
    pub ema: EmaConfig,
}

impl TrainingConfig {
    /// Diffusion Policy's recipe (DESIGN.md 4.3): AdamW lr 1e-4, betas (0.95, 0.999), weight
    /// decay 1e-6, 500 warmup steps, batch 64; LeRobot's default length of 100k steps.
    pub fn diffusion_policy() -> Self {
        Self {
            steps: 100_000,
            batch_size: 64,
            lr: 1e-4,
            warmup_steps: 500,
            betas: [0.95, 0.999],
            weight_decay: 1e-6,
            epsilon: 1e-8,
            ema: EmaConfig::default(),
        }
    }

    /// The CPU recipe of `stereopolicy demo`: 2000 steps of batch 16 (at the same samples per
    /// second, twice the updates of batch 32) at lr 3e-4 after 100 warmup steps; otherwise
    /// Diffusion Policy's. Measurements behind it: docs/results (demo-reach, the learning curve).
    pub fn cpu_small() -> Self {
        Self {
            steps: 2000,
            batch_size: 16,
            lr: 3e-4,
            warmup_steps: 100,
            ..Self::diffusion_policy()
        }
    }

    /// Refuses a recipe that cannot run, naming the field.
    pub fn validate(&self) -> Result<(), PolicyError> {
        let positive = [
            ("training.steps", self.steps),
            ("training.batch_size", self.batch_size),
        ];
        if let Some((field, _)) = positive.iter().find(|(_, v)| *v == 0) {
            return Err(PolicyError::config(field, "must be at least 1"));
        }
        if !(self.lr.is_finite() && self.lr > 0.0) {
            return Err(PolicyError::config(
                "training.lr",
                format!("{} must be a positive number", self.lr),
            ));
        }
        if self.betas.iter().any(|b| !(0.0..1.0).contains(b)) {
            return Err(PolicyError::config(
                "training.betas",
                format!("{:?} must lie in [0, 1)", self.betas),
            ));
        }
        if !(self.epsilon > 0.0 && self.weight_decay >= 0.0) {
            return Err(PolicyError::config(
                "training.epsilon",
                "epsilon must be positive and weight_decay not negative",
            ));
        }
        Ok(())
    }
}
