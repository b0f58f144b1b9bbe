//! Noise schedulers of the diffusion head, matched to Hugging Face diffusers 0.43
//! (`DDPMScheduler`, `DDIMScheduler`) for the configurations Diffusion Policy uses.
//!
//! Every scheduler works on (B, T, Da) action chunks and takes its randomness from an RNG that
//! the caller passes in and seeds.

mod ddim;
mod ddpm;
mod schedule;

pub use ddim::Ddim;
pub use ddpm::Ddpm;
pub use schedule::{BetaSchedule, NoiseSchedule};

use burn::prelude::*;
use rand::RngCore;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use crate::DiffusionError;

/// What the denoising network predicts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PredictionType {
    /// The added noise (Diffusion Policy's default).
    Epsilon,
    /// The clean sample x0.
    Sample,
}

/// Which sampler runs the reverse process.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SchedulerKind {
    Ddpm,
    Ddim,
}

/// One diffusion step of the reverse process, plus the forward (noising) process for training.
pub trait NoiseScheduler: Send + Sync + std::fmt::Debug {
    /// The training schedule (betas, cumulative alphas).
    fn schedule(&self) -> &NoiseSchedule;

    /// What the network is trained to predict.
    fn prediction_type(&self) -> PredictionType;

    /// The inference timesteps, in the order they are visited (descending).
    fn timesteps(&self) -> &[usize];

    /// x_t = sqrt(abar_t) x0 + sqrt(1 - abar_t) noise, with one timestep per batch row.
    ///
    /// x0, noise (B, T, Da); timesteps (B) -> (B, T, Da)
    fn add_noise(&self, x0: Tensor<3>, noise: Tensor<3>, timesteps: &[usize]) -> Tensor<3> {
        self.schedule().add_noise(x0, noise, timesteps)
    }

    /// The standard deviation of the noise the step at timestep `t` adds (0: it draws none).
    fn noise_std(&self, t: usize) -> f64;

    /// The deterministic part of x_t -> x_{t-1} and the standard deviation of the noise added
    /// to it ([`Self::noise_std`]), given the network output at timestep `t` (one of
    /// [`Self::timesteps`]).
    ///
    /// model_output, sample (B, T, Da) -> (B, T, Da), std
    fn step_mean(&self, model_output: Tensor<3>, t: usize, sample: Tensor<3>) -> (Tensor<3>, f64);

    /// x_t -> x_{t-1}, calling `draw` for the (B, T, Da) noise only when the step adds noise
    /// (its std is above 0), so a caller's RNG advances exactly when noise is used.
    ///
    /// model_output, sample (B, T, Da) -> (B, T, Da)
    fn step_drawing(
        &self,
        model_output: Tensor<3>,
        t: usize,
        sample: Tensor<3>,
        draw: &mut dyn FnMut([usize; 3]) -> Tensor<3>,
    ) -> Tensor<3> {
        let dims = sample.dims();
        let (mean, std) = self.step_mean(model_output, t, sample);
        if std > 0.0 { mean + draw(dims) * std } else { mean }
    }

    /// x_t -> x_{t-1} with the noise given (diffusers draws it from its generator).
    ///
    /// model_output, sample, noise (B, T, Da) -> (B, T, Da)
    fn step_with_noise(
        &self,
        model_output: Tensor<3>,
        t: usize,
        sample: Tensor<3>,
        noise: Tensor<3>,
    ) -> Tensor<3> {
        self.step_drawing(model_output, t, sample, &mut |_| noise.clone())
    }

    /// x_t -> x_{t-1}, drawing the noise from `rng`.
    ///
    /// model_output, sample (B, T, Da) -> (B, T, Da)
    fn step(&self, model_output: Tensor<3>, t: usize, sample: Tensor<3>, rng: &mut dyn RngCore) -> Tensor<3> {
        let device = sample.device();
        self.step_drawing(model_output, t, sample, &mut |dims| {
            standard_normal(dims, &device, rng)
        })
    }
}

/// Shows the [`SchedulerConfig::label`], as command lines and reports spell a sampler.
impl std::fmt::Display for SchedulerConfig {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.label())
    }
}

/// Scheduler settings, defaults as in Diffusion Policy's configs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SchedulerConfig {
    pub kind: SchedulerKind,
    #[serde(default = "default_train_timesteps")]
    pub num_train_timesteps: usize,
    #[serde(default = "default_beta_schedule")]
    pub beta_schedule: BetaSchedule,
    #[serde(default = "default_prediction_type")]
    pub prediction_type: PredictionType,
    /// Clamp the predicted x0 to [-clip_sample_range, clip_sample_range].
    #[serde(default = "default_true")]
    pub clip_sample: bool,
    #[serde(default = "default_clip_range")]
    pub clip_sample_range: f32,
    /// Number of reverse steps at inference.
    pub inference_steps: usize,
    /// DDIM only: 0 is deterministic.
    #[serde(default)]
    pub eta: f32,
    /// DDIM only: use alpha_bar = 1 before the first step (diffusers `set_alpha_to_one`).
    #[serde(default = "default_true")]
    pub set_alpha_to_one: bool,
}

fn default_train_timesteps() -> usize {
    100
}
fn default_beta_schedule() -> BetaSchedule {
    BetaSchedule::SquaredcosCapV2
}
fn default_prediction_type() -> PredictionType {
    PredictionType::Epsilon
}
fn default_true() -> bool {
    true
}
fn default_clip_range() -> f32 {
    1.0
}

impl SchedulerConfig {
    /// DDPM as Diffusion Policy trains and samples it: 100 steps each way.
    pub fn ddpm() -> Self {
        Self {
            kind: SchedulerKind::Ddpm,
            num_train_timesteps: default_train_timesteps(),
            beta_schedule: default_beta_schedule(),
            prediction_type: default_prediction_type(),
            clip_sample: true,
            clip_sample_range: default_clip_range(),
            inference_steps: 100,
            eta: 0.0,
            set_alpha_to_one: true,
        }
    }

    /// DDIM with `inference_steps` deterministic steps over the same training schedule.
    pub fn ddim(inference_steps: usize) -> Self {
        Self {
            kind: SchedulerKind::Ddim,
            inference_steps,
            ..Self::ddpm()
        }
    }

    /// The sampler as people name it: `ddpm-100`, `ddim-16`.
    pub fn label(&self) -> String {
        let kind = match self.kind {
            SchedulerKind::Ddpm => "ddpm",
            SchedulerKind::Ddim => "ddim",
        };
        format!("{kind}-{}", self.inference_steps)
    }

    /// Reads a [`Self::label`]: `ddpm` (its 100 steps), `ddpm-N` or `ddim-N`, over the default
    /// training schedule.
    pub fn from_label(label: &str) -> Result<Self, DiffusionError> {
        let bad = || {
            DiffusionError::config(
                "scheduler",
                format!("`{label}`: expected ddpm, ddpm-N or ddim-N (e.g. ddim-8)"),
            )
        };
        let (kind, steps) = label.split_once('-').unwrap_or((label, ""));
        let steps = if steps.is_empty() && kind == "ddpm" {
            default_train_timesteps()
        } else {
            steps.parse().map_err(|_| bad())?
        };
        let config = match kind {
            "ddpm" => Self {
                inference_steps: steps,
                ..Self::ddpm()
            },
            "ddim" => Self::ddim(steps),
            _ => return Err(bad()),
        };
        config.validate()?;
        Ok(config)
    }

    /// Refuses settings that cannot run, naming the field.
    pub fn validate(&self) -> Result<(), DiffusionError> {
        if self.num_train_timesteps < 2 {
            return Err(DiffusionError::config(
                "num_train_timesteps",
                "must be at least 2",
            ));
        }
        if self.inference_steps == 0 || self.inference_steps > self.num_train_timesteps {
            return Err(DiffusionError::config(
                "inference_steps",
                format!(
                    "{} must be in 1..={} (num_train_timesteps)",
                    self.inference_steps, self.num_train_timesteps
                ),
            ));
        }
        if !(self.eta >= 0.0 && self.eta.is_finite()) {
            return Err(DiffusionError::config(
                "eta",
                format!("{} must be finite and >= 0", self.eta),
            ));
        }
        if self.clip_sample_range.is_nan() || self.clip_sample_range <= 0.0 {
            return Err(DiffusionError::config("clip_sample_range", "must be > 0"));
        }
        if let BetaSchedule::Linear { beta_start, beta_end } = self.beta_schedule
            && !(0.0 < beta_start && beta_start <= beta_end && beta_end < 1.0)
        {
            return Err(DiffusionError::config(
                "beta_schedule",
                format!("linear betas need 0 < beta_start <= beta_end < 1, got {beta_start}..{beta_end}"),
            ));
        }
        Ok(())
    }

    /// Validates and builds the scheduler this config names.
    pub fn build(&self) -> Result<Box<dyn NoiseScheduler>, DiffusionError> {
        self.validate()?;
        Ok(match self.kind {
            SchedulerKind::Ddpm => Box::new(Ddpm::new(self)),
            SchedulerKind::Ddim => Box::new(Ddim::new(self)),
        })
    }
}

/// diffusers' "leading" spacing: (0..N) * (N_train / N), descending.
pub(crate) fn leading_timesteps(num_train: usize, inference_steps: usize) -> Vec<usize> {
    let ratio = num_train / inference_steps;
    (0..inference_steps).rev().map(|i| i * ratio).collect()
}

/// What DDPM and DDIM share: the training schedule, the inference timesteps and the x0 estimate.
#[derive(Debug, Clone)]
pub(crate) struct SamplerBase {
    pub schedule: NoiseSchedule,
    pub timesteps: Vec<usize>,
    pub step_ratio: usize,
    pub prediction_type: PredictionType,
    pub clip_sample_range: Option<f32>,
}

impl SamplerBase {
    /// From a config that [`SchedulerConfig::validate`] accepted.
    pub fn new(config: &SchedulerConfig) -> Self {
        Self {
            schedule: NoiseSchedule::new(config.beta_schedule, config.num_train_timesteps),
            timesteps: leading_timesteps(config.num_train_timesteps, config.inference_steps),
            step_ratio: config.num_train_timesteps / config.inference_steps,
            prediction_type: config.prediction_type,
            clip_sample_range: config.clip_sample.then_some(config.clip_sample_range),
        }
    }

    /// (alpha_bar_t, alpha_bar_prev), where the step before the first uses `final_alpha_bar`.
    pub fn alpha_bars(&self, t: usize, final_alpha_bar: f64) -> (f64, f64) {
        let ac = &self.schedule.alphas_cumprod;
        let prev = t
            .checked_sub(self.step_ratio)
            .map_or(final_alpha_bar, |p| ac[p] as f64);
        (ac[t] as f64, prev)
    }

    /// The network's estimate of x0 at cumulative alpha `alpha_bar_t`, before clipping.
    pub fn predict_x0(&self, model_output: Tensor<3>, sample: Tensor<3>, alpha_bar_t: f64) -> Tensor<3> {
        match self.prediction_type {
            PredictionType::Epsilon => {
                (sample - model_output * (1.0 - alpha_bar_t).sqrt()) / alpha_bar_t.sqrt()
            }
            PredictionType::Sample => model_output,
        }
    }

    /// x0 clamped to the clip range when clipping is on.
    pub fn clip(&self, x0: Tensor<3>) -> Tensor<3> {
        match self.clip_sample_range {
            Some(range) => x0.clamp(-range, range),
            None => x0,
        }
    }
}

/// Standard normal noise of `shape` drawn from `rng` (row-major order).
pub fn standard_normal<const D: usize>(
    shape: [usize; D],
    device: &Device,
    rng: &mut dyn RngCore,
) -> Tensor<D> {
    let n: usize = shape.iter().product();
    let values: Vec<f32> = (0..n).map(|_| StandardNormal.sample(rng)).collect();
    Tensor::from_data(TensorData::new(values, shape), device)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn leading_spacing_matches_diffusers() {
        assert_eq!(leading_timesteps(100, 8), vec![84, 72, 60, 48, 36, 24, 12, 0]);
        assert_eq!(leading_timesteps(100, 100)[..3], [99, 98, 97]);
    }

    #[test]
    fn refuses_bad_inference_steps() {
        assert_eq!(
            SchedulerConfig::from_label("ddim-8").unwrap(),
            SchedulerConfig::ddim(8)
        );
        assert_eq!(SchedulerConfig::from_label("ddpm").unwrap().label(), "ddpm-100");
        assert!(SchedulerConfig::from_label("euler-3").is_err());
        let err = SchedulerConfig::ddim(0).validate().unwrap_err().to_string();
        assert!(err.contains("inference_steps"), "{err}");
        let err = SchedulerConfig::ddim(101).validate().unwrap_err().to_string();
        assert!(err.contains("inference_steps"), "{err}");
        assert!(SchedulerConfig::ddim(16).validate().is_ok());
    }
}
