//! diffusers' DDPM / DDIM as a source configures them, into our sampler. Only the training
//! schedule and a few switches are configured; DDIM runs with eta 0.

use std::path::Path;

use sp_diffusion::{BetaSchedule, PredictionType, SchedulerConfig, SchedulerKind};

use crate::ImportError;

/// A scheduler's fields as the source's config names them (`key` prefixes their names in errors).
pub struct DiffusersScheduler<'a> {
    pub key: &'a str,
    pub kind: SchedulerKind,
    pub num_train_timesteps: usize,
    pub beta_schedule: &'a str,
    pub beta_start: f32,
    pub beta_end: f32,
    pub prediction_type: &'a str,
    pub clip_sample: bool,
    pub clip_sample_range: f32,
    /// None: every training step.
    pub inference_steps: Option<usize>,
    pub set_alpha_to_one: bool,
}

impl DiffusersScheduler<'_> {
    pub fn translate(&self, path: &Path) -> Result<SchedulerConfig, ImportError> {
        let refuse = |field: &str, value: &str| {
            Err(ImportError::key(
                path,
                &format!("{}{field}", self.key),
                format!("is {value:?}, which is not supported"),
            ))
        };
        let beta_schedule = match self.beta_schedule {
            "squaredcos_cap_v2" => BetaSchedule::SquaredcosCapV2,
            "linear" => BetaSchedule::Linear {
                beta_start: self.beta_start,
                beta_end: self.beta_end,
            },
            other => return refuse("beta_schedule", other),
        };
        let prediction_type = match self.prediction_type {
            "epsilon" => PredictionType::Epsilon,
            "sample" => PredictionType::Sample,
            other => return refuse("prediction_type", other),
        };
        Ok(SchedulerConfig {
            kind: self.kind,
            num_train_timesteps: self.num_train_timesteps,
            beta_schedule,
            prediction_type,
            clip_sample: self.clip_sample,
            clip_sample_range: self.clip_sample_range,
            inference_steps: self.inference_steps.unwrap_or(self.num_train_timesteps),
            eta: 0.0,
            set_alpha_to_one: self.set_alpha_to_one,
        })
    }
}
