//! DDPM (Ho et al. 2020) reverse step with `fixed_small` variance, as diffusers'
//! `DDPMScheduler.step`.

use burn::prelude::*;
use rand::RngCore;

use super::{
    NoiseSchedule, NoiseScheduler, PredictionType, SchedulerConfig, leading_timesteps, predict_x0,
    standard_normal,
};

/// Ancestral DDPM sampler.
#[derive(Debug, Clone)]
pub struct Ddpm {
    schedule: NoiseSchedule,
    timesteps: Vec<usize>,
    step_ratio: usize,
    prediction_type: PredictionType,
    clip_sample_range: Option<f32>,
}

impl Ddpm {
    /// Builds from a config that [`SchedulerConfig::validate`] accepted.
    pub fn new(config: &SchedulerConfig) -> Self {
        let schedule = NoiseSchedule::new(config.beta_schedule, config.num_train_timesteps);
        Self {
            timesteps: leading_timesteps(config.num_train_timesteps, config.inference_steps),
            step_ratio: config.num_train_timesteps / config.inference_steps,
            schedule,
            prediction_type: config.prediction_type,
            clip_sample_range: config.clip_sample.then_some(config.clip_sample_range),
        }
    }

    /// The step with its variance noise given (diffusers draws it from its generator).
    ///
    /// model_output, sample, noise (B, T, Da) -> (B, T, Da)
    pub fn step_with_noise(
        &self,
        model_output: Tensor<3>,
        t: usize,
        sample: Tensor<3>,
        noise: Tensor<3>,
    ) -> Tensor<3> {
        let (mean, std) = self.mean_and_std(model_output, t, sample);
        match std {
            Some(std) => mean + noise * std,
            None => mean,
        }
    }

    /// Posterior mean of x_{t-1} and its standard deviation (None at t = 0).
    fn mean_and_std(&self, model_output: Tensor<3>, t: usize, sample: Tensor<3>) -> (Tensor<3>, Option<f64>) {
        let ac = &self.schedule.alphas_cumprod;
        let alpha_prod_t = ac[t] as f64;
        let alpha_prod_prev = t.checked_sub(self.step_ratio).map_or(1.0, |p| ac[p] as f64);
        let beta_prod_t = 1.0 - alpha_prod_t;
        let beta_prod_prev = 1.0 - alpha_prod_prev;
        let current_alpha = alpha_prod_t / alpha_prod_prev;
        let current_beta = 1.0 - current_alpha;

        let mut x0 = predict_x0(self.prediction_type, model_output, sample.clone(), alpha_prod_t);
        if let Some(range) = self.clip_sample_range {
            x0 = x0.clamp(-range, range);
        }
        let x0_coeff = alpha_prod_prev.sqrt() * current_beta / beta_prod_t;
        let sample_coeff = current_alpha.sqrt() * beta_prod_prev / beta_prod_t;
        let mean = x0 * x0_coeff + sample * sample_coeff;
        let std = (t > 0).then(|| {
            let variance = (beta_prod_prev / beta_prod_t * current_beta).max(1e-20);
            variance.sqrt()
        });
        (mean, std)
    }
}

impl NoiseScheduler for Ddpm {
    fn schedule(&self) -> &NoiseSchedule {
        &self.schedule
    }

    fn prediction_type(&self) -> PredictionType {
        self.prediction_type
    }

    fn timesteps(&self) -> &[usize] {
        &self.timesteps
    }

    fn step(&self, model_output: Tensor<3>, t: usize, sample: Tensor<3>, rng: &mut dyn RngCore) -> Tensor<3> {
        let device = sample.device();
        let dims = sample.dims();
        let (mean, std) = self.mean_and_std(model_output, t, sample);
        match std {
            Some(std) => mean + standard_normal(dims, &device, rng) * std,
            None => mean,
        }
    }
}
