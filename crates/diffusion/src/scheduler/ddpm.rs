//! DDPM (Ho et al. 2020) reverse step with `fixed_small` variance, as diffusers'
//! `DDPMScheduler.step`.

use burn::prelude::*;

use super::{NoiseSchedule, NoiseScheduler, PredictionType, SamplerBase, SchedulerConfig};

/// Ancestral DDPM sampler.
#[derive(Debug, Clone)]
pub struct Ddpm {
    base: SamplerBase,
}

impl Ddpm {
    /// Builds from a config that [`SchedulerConfig::validate`] accepted.
    pub fn new(config: &SchedulerConfig) -> Self {
        Self {
            base: SamplerBase::new(config),
        }
    }
}

impl NoiseScheduler for Ddpm {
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
        if t == 0 {
            return 0.0;
        }
        let (alpha_bar_t, alpha_bar_prev) = self.base.alpha_bars(t, 1.0);
        let current_beta = 1.0 - alpha_bar_t / alpha_bar_prev;
        ((1.0 - alpha_bar_prev) / (1.0 - alpha_bar_t) * current_beta)
            .max(1e-20)
            .sqrt()
    }

    /// Posterior mean of x_{t-1} and its standard deviation (0 at t = 0).
    fn step_mean(&self, model_output: Tensor<3>, t: usize, sample: Tensor<3>) -> (Tensor<3>, f64) {
        let (alpha_bar_t, alpha_bar_prev) = self.base.alpha_bars(t, 1.0);
        let (beta_bar_t, beta_bar_prev) = (1.0 - alpha_bar_t, 1.0 - alpha_bar_prev);
        let current_alpha = alpha_bar_t / alpha_bar_prev;
        let current_beta = 1.0 - current_alpha;

        let x0 = self
            .base
            .clip(self.base.predict_x0(model_output, sample.clone(), alpha_bar_t));
        let x0_coeff = alpha_bar_prev.sqrt() * current_beta / beta_bar_t;
        let sample_coeff = current_alpha.sqrt() * beta_bar_prev / beta_bar_t;
        let mean = x0 * x0_coeff + sample * sample_coeff;
        (mean, self.noise_std(t))
    }
}
