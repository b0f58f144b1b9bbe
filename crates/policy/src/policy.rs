//! `DiffusionPolicy`: observation encoder + ConditionalUnet1D + scheduler + normalizers, one
//! code path for every encoder variant.
//!
//! views -> encoder -> (B, To, F); state (B, To, Ds) -> normalise; concat -> (B, To, F + Ds) ->
//! flatten time-major to the global condition (B, To*(F + Ds)) -> UNet + scheduler ->
//! action chunk (B, T, Da) -> unnormalise.

use std::sync::Arc;

use burn::prelude::*;
use rand::RngCore;
use serde::{Deserialize, Serialize};
use sp_diffusion::{
    ConditionalUnet1D, NoiseScheduler, SchedulerConfig, UnetConfig, UnetPreset, denoising_loss, sample_chunk,
};

use crate::encoder::{EncoderConfig, EncoderVariant, ObsEncoder, ObsEncoderModule};
use crate::{LinearNormalizer, ObsBatch, ObsHistory, PolicyError};

/// Ta of Diffusion Policy's recipe (and of every preset here): actions executed per chunk.
pub const DEFAULT_ACTION_STEPS: usize = 8;

/// Everything that defines a policy; saved with its weights.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PolicyConfig {
    pub encoder: EncoderConfig,
    /// Ds: proprioceptive state dimension.
    pub state_dim: usize,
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

impl PolicyConfig {
    /// To 2, T 16, Ta 8, DDPM 100 steps, with the UNet preset's widths.
    pub fn new(encoder: EncoderConfig, state_dim: usize, action_dim: usize, preset: UnetPreset) -> Self {
        Self {
            encoder,
            state_dim,
            action_dim,
            obs_steps: 2,
            horizon: 16,
            action_steps: DEFAULT_ACTION_STEPS,
            down_dims: preset.down_dims(),
            scheduler: SchedulerConfig::ddpm(),
        }
    }

    /// A policy on state vectors only.
    pub fn state_only(state_dim: usize, action_dim: usize, preset: UnetPreset) -> Self {
        Self::new(EncoderConfig::StateOnly, state_dim, action_dim, preset)
    }

    /// G = To x (F + Ds): the UNet's global condition width.
    pub fn global_cond_dim(&self) -> usize {
        self.obs_steps * (self.encoder.feature_dim() + self.state_dim)
    }

    /// The UNet configuration this policy implies.
    pub fn unet(&self) -> UnetConfig {
        UnetConfig {
            horizon: self.horizon,
            down_dims: self.down_dims.clone(),
            ..UnetConfig::cpu_small(self.action_dim, self.global_cond_dim())
        }
    }

    /// Refuses impossible combinations, naming the field.
    pub fn validate(&self) -> Result<(), PolicyError> {
        let bad = |field: &str, reason: String| PolicyError::Data {
            field: field.to_string(),
            reason,
        };
        if self.global_cond_dim() == 0 {
            return Err(bad(
                "state_dim",
                "a policy without images needs a state of at least 1 dimension".into(),
            ));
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
        self.encoder.validate()?;
        self.unet().validate()?;
        self.scheduler.validate()?;
        Ok(())
    }
}

/// Encoder and UNet weights plus the normalizers fitted on the training data.
#[derive(Module, Debug)]
pub struct DiffusionPolicy {
    /// None for a state-only policy.
    pub encoder: Option<ObsEncoderModule>,
    pub unet: ConditionalUnet1D,
    #[module(skip)]
    pub state_normalizer: LinearNormalizer,
    #[module(skip)]
    pub action_normalizer: LinearNormalizer,
    #[module(skip)]
    config: PolicyConfig,
    #[module(skip)]
    scheduler: Arc<dyn NoiseScheduler>,
}

impl DiffusionPolicy {
    /// A fresh policy; the normalizers must match Ds and Da.
    pub fn new(
        config: PolicyConfig,
        state_normalizer: LinearNormalizer,
        action_normalizer: LinearNormalizer,
        device: &Device,
    ) -> Result<Self, PolicyError> {
        config.validate()?;
        for (name, n, dim) in [
            ("state_normalizer", &state_normalizer, config.state_dim),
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
            encoder: ObsEncoderModule::new(&config.encoder, device)?,
            unet: config.unet().init(device)?,
            scheduler: Arc::from(config.scheduler.build()?),
            state_normalizer,
            action_normalizer,
            config,
        })
    }

    pub fn config(&self) -> &PolicyConfig {
        &self.config
    }

    /// The same weights sampled by another sampler (e.g. DDIM with fewer steps): `sampler`
    /// gives the kind, the inference steps and eta; the training schedule (timesteps, betas,
    /// prediction type, clipping) stays the model's, so a label such as `ddim-16` fits any
    /// checkpoint.
    pub fn with_scheduler(mut self, sampler: SchedulerConfig) -> Result<Self, PolicyError> {
        let scheduler = SchedulerConfig {
            kind: sampler.kind,
            inference_steps: sampler.inference_steps,
            eta: sampler.eta,
            ..self.config.scheduler.clone()
        };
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

    /// Observations in data units -> global condition (B, To*(F + Ds)) in normalised units.
    /// With `rng`, train-time augmentation (random crops); without, center crops.
    fn condition(&self, obs: &ObsBatch, rng: Option<&mut dyn RngCore>) -> Result<Tensor<2>, PolicyError> {
        let c = &self.config;
        let [b, to, ds] = obs.state.dims();
        self.check("state (B, To, Ds)", &[b, to, ds], &[b, c.obs_steps, c.state_dim])?;
        if let Some(images) = c.encoder.images() {
            obs.check_views(images.views, images.image_size, c.encoder.needs_right_images())?;
        }
        let state = self.state_normalizer.normalize(obs.state.clone());
        let per_step = match &self.encoder {
            // (B, To, F) ++ (B, To, Ds) -> (B, To, F + Ds)
            Some(encoder) => Tensor::cat(vec![encoder.encode(&obs.views, rng), state], 2),
            None => state,
        };
        let width = per_step.dims()[2];
        // (B, To, F + Ds) -> (B, To*(F + Ds)), time-major
        Ok(per_step.reshape([b, to * width]))
    }

    /// The UNet's global condition for observations in data units, as sampling computes it
    /// (center crops): obs (B, To, ...) -> (B, To*(F + Ds)). Benchmarks time encoding with it.
    pub fn global_condition(&self, obs: &ObsBatch) -> Result<Tensor<2>, PolicyError> {
        self.condition(obs, None)
    }

    /// The encoder variant of this policy.
    pub fn variant(&self) -> EncoderVariant {
        match &self.config.encoder {
            EncoderConfig::StateOnly => EncoderVariant::StateOnly,
            EncoderConfig::Stereo(_) => EncoderVariant::Stereo,
            EncoderConfig::Rgb(r) if r.right_as_camera => EncoderVariant::MultiView,
            EncoderConfig::Rgb(_) => EncoderVariant::Rgb,
        }
    }

    /// Denoising loss on a batch in data units.
    ///
    /// obs (B, To, ...), actions (B, T, Da) -> scalar (1)
    /// `noise_samples` K > 1 draws K noise levels per observation (the encoder runs once, the
    /// UNet on B*K rows): a lower-variance gradient for the encoder at the UNet's cost.
    pub fn loss(
        &self,
        obs: &ObsBatch,
        actions: Tensor<3>,
        noise_samples: usize,
        rng: &mut dyn RngCore,
    ) -> Result<Tensor<1>, PolicyError> {
        let [b, t, a] = actions.dims();
        self.check(
            "actions (B, T, Da)",
            &[b, t, a],
            &[obs.batch_size(), self.config.horizon, self.config.action_dim],
        )?;
        let cond = self.condition(obs, Some(&mut *rng))?;
        let actions = self.action_normalizer.normalize(actions);
        let k = noise_samples.max(1);
        // (B, ..) -> (K*B, ..): the batch tiled K times, rows of cond and actions still paired.
        let (cond, actions) = if k > 1 {
            (cond.repeat_dim(0, k), actions.repeat_dim(0, k))
        } else {
            (cond, actions)
        };
        Ok(denoising_loss(&self.unet, self.scheduler(), actions, cond, rng))
    }

    /// The device the weights live on.
    pub fn device(&self) -> Device {
        self.unet.final_conv.weight.val().device()
    }

    /// What to do now in one episode: samples a chunk for the history (To steps) and returns its
    /// Ta executable actions, steps To-1 .. To-1+Ta, as (Ta, Da) rows in data units.
    pub fn act(&self, history: &ObsHistory, rng: &mut dyn RngCore) -> Result<Vec<Vec<f32>>, PolicyError> {
        let image_size = self.config.encoder.images().map_or([0, 0], |i| i.image_size);
        let chunk = self.sample(&history.batch(image_size, &self.device()), rng)?;
        let [_, t, da] = chunk.dims();
        let values = chunk
            .into_data()
            .try_to_vec::<f32>()
            .map_err(|e| PolicyError::Data {
                field: "sampled actions".into(),
                reason: format!("{e:?}"),
            })?;
        let first = self.config.obs_steps - 1;
        Ok((first..(first + self.config.action_steps).min(t))
            .map(|k| values[k * da..(k + 1) * da].to_vec())
            .collect())
    }

    /// Samples a chunk of T actions in data units. obs (B, To, ...) -> (B, T, Da)
    pub fn sample(&self, obs: &ObsBatch, rng: &mut dyn RngCore) -> Result<Tensor<3>, PolicyError> {
        let cond = self.condition(obs, None)?;
        let chunk = sample_chunk(&self.unet, self.scheduler(), cond, rng);
        Ok(self.action_normalizer.unnormalize(chunk))
    }
}
