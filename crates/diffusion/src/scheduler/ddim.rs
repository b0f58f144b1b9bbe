//! DDIM (Song et al. 2021) reverse step, as diffusers' `DDIMScheduler.step` with
//! `use_clipped_model_output = False`.

use burn::prelude::*;

use super::{NoiseSchedule, NoiseScheduler, PredictionType, SamplerBase, SchedulerConfig};

/// Deterministic (eta = 0) or stochastic DDIM sampler.
#[derive(Debug, Clone)]
pub struct Ddim {
    base: SamplerBase,
    eta: f64,
    /// alpha_bar before the first training step: 1 with `set_alpha_to_one`, else alpha_bar_0.
    final_alpha_bar: f64,
}

impl Ddim {
    /// Builds from a config that [`SchedulerConfig::validate`] accepted.
    pub fn new(config: &SchedulerConfig) -> Self {
        let base = SamplerBase::new(config);
        let final_alpha_bar = if config.set_alpha_to_one {
            1.0
        } else {
            base.schedule.alphas_cumprod[0] as f64
        };
        Self {
            base,
            eta: config.eta as f64,
            final_alpha_bar,
        }
    }
}

impl NoiseScheduler for Ddim {
    fn schedule(&self) -> &NoiseSchedule {
        &self.base.schedule
    }

    fn prediction_type(&self) -> PredictionType {
        self.base.prediction_type
    }

    fn timesteps(&self) -> &[usize] {
        &self.base.timesteps
    }

    fn noise_std(&self, t: usize) -> f64 {
        let (alpha_bar_t, alpha_bar_prev) = self.base.alpha_bars(t, self.final_alpha_bar);
        let variance = (1.0 - alpha_bar_prev) / (1.0 - alpha_bar_t) * (1.0 - alpha_bar_t / alpha_bar_prev);
        self.eta * variance.sqrt()
    }

    fn step_mean(&self, model_output: Tensor<3>, t: usize, sample: Tensor<3>) -> (Tensor<3>, f64) {
        let (alpha_bar_t, alpha_bar_prev) = self.base.alpha_bars(t, self.final_alpha_bar);
        let beta_bar_t = 1.0 - alpha_bar_t;
        let x0 = self
            .base
            .predict_x0(model_output.clone(), sample.clone(), alpha_bar_t);
        // The noise estimate comes from the unclipped x0, as in diffusers.
        let epsilon = match self.base.prediction_type {
            PredictionType::Epsilon => model_output,
            PredictionType::Sample => (sample - x0.clone() * alpha_bar_t.sqrt()) / beta_bar_t.sqrt(),
        };
        let x0 = self.base.clip(x0);
        let std = self.noise_std(t);
        let direction = epsilon * (1.0 - alpha_bar_prev - std * std).max(0.0).sqrt();
        (x0 * alpha_bar_prev.sqrt() + direction, std)
    }
}
