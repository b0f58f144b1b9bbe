//! A diffusion policy conditioned on low-dimensional observations.
//!
//! obs (B, To, Do) -> normalise -> flatten to the global condition (B, To*Do) ->
//! ConditionalUnet1D + scheduler -> action chunk (B, T, Da) -> unnormalise.

use std::sync::Arc;

use burn::prelude::*;
use rand::RngCore;
use serde::{Deserialize, Serialize};
use sp_diffusion::{
    ConditionalUnet1D, NoiseScheduler, SchedulerConfig, UnetConfig, UnetPreset, denoising_loss, sample_chunk,
};

use crate::{LinearNormalizer, PolicyError};

/// Everything that defines a low-dim policy; saved with its weights.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LowDimPolicyConfig {
    /// Do: observation (state) dimension.
    pub obs_dim: usize,
    /// Da: action dimension.
    pub action_dim: usize,
    /// To: observation steps the policy sees.
    pub obs_steps: usize,
    /// T: predicted horizon.
    pub horizon: usize,
    /// Ta: actions executed per predicted chunk.
    pub action_steps: usize,
    /// UNet level widths.
    pub down_dims: Vec<usize>,
    pub scheduler: SchedulerConfig,
}

impl LowDimPolicyConfig {
    /// To 2, T 16, Ta 8, DDPM 100 steps, with the UNet preset's widths.
    pub fn new(obs_dim: usize, action_dim: usize, preset: UnetPreset) -> Self {
        Self {
            obs_dim,
            action_dim,
            obs_steps: 2,
            horizon: 16,
            action_steps: 8,
            down_dims: preset.down_dims(),
            scheduler: SchedulerConfig::ddpm(),
        }
    }

    /// The UNet configuration this policy implies.
    pub fn unet(&self) -> UnetConfig {
        UnetConfig {
            horizon: self.horizon,
            down_dims: self.down_dims.clone(),
            ..UnetConfig::cpu_small(self.action_dim, self.obs_steps * self.obs_dim)
        }
    }

    /// Refuses impossible combinations, naming the field.
    pub fn validate(&self) -> Result<(), PolicyError> {
        let bad = |field: &str, reason: String| PolicyError::Data {
            field: field.to_string(),
            reason,
        };
        if self.obs_dim == 0 {
            return Err(bad("obs_dim", "must be at least 1".into()));
        }
        if self.obs_steps == 0 {
            return Err(bad("obs_steps", "must be at least 1".into()));
        }
        if self.action_steps == 0 || self.obs_steps - 1 + self.action_steps > self.horizon {
            return Err(bad(
                "action_steps",
                format!(
                    "{} executed actions from index To-1 = {} do not fit the horizon {}",
                    self.action_steps,
                    self.obs_steps - 1,
                    self.horizon
                ),
            ));
        }
        self.unet().validate()?;
        self.scheduler.validate()?;
        Ok(())
    }
}

/// UNet weights plus the normalizers fitted on the training data.
#[derive(Module, Debug)]
pub struct LowDimPolicy {
    pub unet: ConditionalUnet1D,
    #[module(skip)]
    pub obs_normalizer: LinearNormalizer,
    #[module(skip)]
    pub action_normalizer: LinearNormalizer,
    #[module(skip)]
    config: LowDimPolicyConfig,
    #[module(skip)]
    scheduler: Arc<dyn NoiseScheduler>,
}

impl LowDimPolicy {
    /// A fresh policy; the normalizers must match Do and Da.
    pub fn new(
        config: LowDimPolicyConfig,
        obs_normalizer: LinearNormalizer,
        action_normalizer: LinearNormalizer,
        device: &Device,
    ) -> Result<Self, PolicyError> {
        config.validate()?;
        for (name, n, dim) in [
            ("obs_normalizer", &obs_normalizer, config.obs_dim),
            ("action_normalizer", &action_normalizer, config.action_dim),
        ] {
            if n.dim() != dim {
                return Err(PolicyError::Shape {
                    name: name.into(),
                    expected: vec![dim],
                    found: vec![n.dim()],
                });
            }
        }
        Ok(Self {
            unet: config.unet().init(device)?,
            scheduler: Arc::from(config.scheduler.build()?),
            obs_normalizer,
            action_normalizer,
            config,
        })
    }

    pub fn config(&self) -> &LowDimPolicyConfig {
        &self.config
    }

    /// The same weights sampled with another scheduler (e.g. DDIM with fewer steps), which must
    /// share the training schedule.
    pub fn with_scheduler(mut self, scheduler: SchedulerConfig) -> Result<Self, PolicyError> {
        let trained = &self.config.scheduler;
        if scheduler.num_train_timesteps != trained.num_train_timesteps
            || scheduler.beta_schedule != trained.beta_schedule
            || scheduler.prediction_type != trained.prediction_type
        {
            return Err(PolicyError::Data {
                field: "scheduler".into(),
                reason:
                    "must keep the training schedule (num_train_timesteps, beta_schedule, prediction_type)"
                        .into(),
            });
        }
        self.scheduler = Arc::from(scheduler.build()?);
        self.config.scheduler = scheduler;
        Ok(self)
    }

    /// The noise scheduler the config names.
    pub fn scheduler(&self) -> &dyn NoiseScheduler {
        self.scheduler.as_ref()
    }

    fn check(&self, name: &str, found: &[usize], expected: &[usize]) -> Result<(), PolicyError> {
        if found == expected {
            Ok(())
        } else {
            Err(PolicyError::Shape {
                name: name.into(),
                expected: expected.to_vec(),
                found: found.to_vec(),
            })
        }
    }

    /// obs (B, To, Do) in data units -> global condition (B, To*Do) in normalised units.
    fn condition(&self, obs: Tensor<3>) -> Result<Tensor<2>, PolicyError> {
        let [b, to, d] = obs.dims();
        self.check(
            "obs (B, To, Do)",
            &[b, to, d],
            &[b, self.config.obs_steps, self.config.obs_dim],
        )?;
        // (B, To, Do) -> (B, To*Do), time-major
        Ok(self.obs_normalizer.normalize(obs).reshape([b, to * d]))
    }

    /// Denoising loss on a batch in data units.
    ///
    /// obs (B, To, Do), actions (B, T, Da) -> scalar (1)
    pub fn loss(
        &self,
        obs: Tensor<3>,
        actions: Tensor<3>,
        rng: &mut dyn RngCore,
    ) -> Result<Tensor<1>, PolicyError> {
        let [b, t, a] = actions.dims();
        self.check(
            "actions (B, T, Da)",
            &[b, t, a],
            &[obs.dims()[0], self.config.horizon, self.config.action_dim],
        )?;
        let cond = self.condition(obs)?;
        let actions = self.action_normalizer.normalize(actions);
        Ok(denoising_loss(&self.unet, self.scheduler(), actions, cond, rng))
    }

    /// Samples a chunk of T actions in data units. obs (B, To, Do) -> (B, T, Da)
    pub fn sample(&self, obs: Tensor<3>, rng: &mut dyn RngCore) -> Result<Tensor<3>, PolicyError> {
        let cond = self.condition(obs)?;
        let chunk = sample_chunk(&self.unet, self.scheduler(), cond, rng);
        Ok(self.action_normalizer.unnormalize(chunk))
    }
}
