//! DDIM (Song et al. 2021) reverse step, as diffusers' `DDIMScheduler.step` with
//! `use_clipped_model_output = False`.

use burn::prelude::*;
use rand::RngCore;

use super::{
    NoiseSchedule, NoiseScheduler, PredictionType, SchedulerConfig, leading_timesteps, predict_x0,
    standard_normal,
};

/// Deterministic (eta = 0) or stochastic DDIM sampler.
#[derive(Debug, Clone)]
pub struct Ddim {
    schedule: NoiseSchedule,
    timesteps: Vec<usize>,
    step_ratio: usize,
    prediction_type: PredictionType,
    clip_sample_range: Option<f32>,
    eta: f64,
    final_alpha_cumprod: f64,
}

impl Ddim {
    /// Builds from a config that [`SchedulerConfig::validate`] accepted.
    pub fn new(config: &SchedulerConfig) -> Self {
        let schedule = NoiseSchedule::new(config.beta_schedule, config.num_train_timesteps);
        let final_alpha_cumprod = if config.set_alpha_to_one {
            1.0
        } else {
            schedule.alphas_cumprod[0] as f64
        };
        Self {
            timesteps: leading_timesteps(config.num_train_timesteps, config.inference_steps),
            step_ratio: config.num_train_timesteps / config.inference_steps,
            schedule,
            prediction_type: config.prediction_type,
            clip_sample_range: config.clip_sample.then_some(config.clip_sample_range),
            eta: config.eta as f64,
            final_alpha_cumprod,
        }
    }

    /// The step with its noise given (used only when eta > 0).
    ///
    /// model_output, sample, noise (B, T, Da) -> (B, T, Da)
    pub fn step_with_noise(
        &self,
        model_output: Tensor<3>,
        t: usize,
        sample: Tensor<3>,
        noise: Tensor<3>,
    ) -> Tensor<3> {
        let (prev, std) = self.deterministic_part(model_output, t, sample);
        if std > 0.0 { prev + noise * std } else { prev }
    }

    /// x_{t-1} without its noise term, and the noise's standard deviation.
    fn deterministic_part(&self, model_output: Tensor<3>, t: usize, sample: Tensor<3>) -> (Tensor<3>, f64) {
        let ac = &self.schedule.alphas_cumprod;
        let alpha_prod_t = ac[t] as f64;
        let alpha_prod_prev = t
            .checked_sub(self.step_ratio)
            .map_or(self.final_alpha_cumprod, |p| ac[p] as f64);
        let beta_prod_t = 1.0 - alpha_prod_t;
        let beta_prod_prev = 1.0 - alpha_prod_prev;

        let x0 = predict_x0(
            self.prediction_type,
            model_output.clone(),
            sample.clone(),
            alpha_prod_t,
        );
        // The noise estimate comes from the unclipped x0, as in diffusers.
        let epsilon = match self.prediction_type {
            PredictionType::Epsilon => model_output,
            PredictionType::Sample => (sample - x0.clone() * alpha_prod_t.sqrt()) / beta_prod_t.sqrt(),
        };
        let x0 = match self.clip_sample_range {
            Some(range) => x0.clamp(-range, range),
            None => x0,
        };
        let variance = beta_prod_prev / beta_prod_t * (1.0 - alpha_prod_t / alpha_prod_prev);
        let std = self.eta * variance.sqrt();
        let direction = epsilon * (1.0 - alpha_prod_prev - std * std).max(0.0).sqrt();
        (x0 * alpha_prod_prev.sqrt() + direction, std)
    }
}

impl NoiseScheduler for Ddim {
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
        let (prev, std) = self.deterministic_part(model_output, t, sample);
        if std > 0.0 {
            prev + standard_normal(dims, &device, rng) * std
        } else {
            prev
        }
    }
}
