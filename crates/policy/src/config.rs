//! `PolicyConfig`: everything that defines a policy, composed by one whole-pipeline preset
//! (`paper`, `real`, `cpu-small`) from the parts' own configs, validated once, and saved with the
//! weights. A part's preset never fills another part's fields: the encoder's comes from
//! [`EncoderConfig`], the UNet's from [`UnetArchitecture`], the sampler's from
//! [`SchedulerConfig`], the training recipe's from [`TrainingConfig`].

use serde::{Deserialize, Serialize};
use sp_diffusion::{PredictionType, SchedulerConfig, UnetArchitecture, UnetConfig};

use crate::encoder::{EncoderConfig, EncoderVariant, ImageConfig};
use crate::{PolicyError, TrainingConfig};

/// A whole policy at one size: encoder, UNet, scheduler and training recipe together.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PolicyPreset {
    /// The paper's simulation setting: ResNet18 + FPN at P2 with frozen DINOv2 on the external
    /// view, the Stereo Transformer of appendix A, the UNet [512, 1024, 2048] (about 256M
    /// parameters), epsilon prediction, Diffusion Policy's optimiser recipe.
    Paper,
    /// As `paper` with Diffusion Policy's real-robot UNet [256, 512, 1024].
    Real,
    /// Trains on a 2-core CPU in minutes: a quarter-width encoder at P3, the UNet
    /// [64, 128, 256], sample prediction and the demo's recipe.
    CpuSmall,
}

/// What a dataset gives a policy: its cameras and its vectors.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct DataShape {
    /// V: camera views (each a stereo pair).
    pub views: usize,
    /// (H, W) of the recorded images.
    pub image_size: [usize; 2],
    /// Ds: proprioceptive state dimension.
    pub state_dim: usize,
    /// Da: action dimension.
    pub action_dim: usize,
}

impl DataShape {
    /// Data without cameras.
    pub fn state_only(state_dim: usize, action_dim: usize) -> Self {
        Self {
            views: 0,
            image_size: [0, 0],
            state_dim,
            action_dim,
        }
    }
}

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
    pub unet: UnetArchitecture,
    /// The training schedule and the sampler the policy is saved with.
    pub scheduler: SchedulerConfig,
    pub training: TrainingConfig,
}

impl PolicyPreset {
    /// The preset's observation encoder of `variant` for `images`.
    pub fn encoder(self, variant: EncoderVariant, images: ImageConfig) -> EncoderConfig {
        match self {
            Self::Paper | Self::Real => EncoderConfig::paper(variant, images),
            Self::CpuSmall => EncoderConfig::cpu_small(variant, images),
        }
    }

    pub fn unet(self) -> UnetArchitecture {
        match self {
            Self::Paper => UnetArchitecture::paper(),
            Self::Real => UnetArchitecture::real(),
            Self::CpuSmall => UnetArchitecture::cpu_small(),
        }
    }

    /// DDPM-100; `cpu-small` predicts the clean chunk: at CPU budgets a policy trained to
    /// predict it learns to use its observation far sooner than one predicting the noise
    /// (docs/results).
    pub fn scheduler(self) -> SchedulerConfig {
        match self {
            Self::Paper | Self::Real => SchedulerConfig::ddpm(),
            Self::CpuSmall => SchedulerConfig {
                prediction_type: PredictionType::Sample,
                ..SchedulerConfig::ddpm()
            },
        }
    }

    pub fn training(self) -> TrainingConfig {
        match self {
            Self::Paper | Self::Real => TrainingConfig::diffusion_policy(),
            Self::CpuSmall => TrainingConfig::cpu_small(),
        }
    }
}

impl PolicyConfig {
    /// The preset `preset` with encoder `variant` for data of `shape` (the one factory).
    pub fn preset(preset: PolicyPreset, variant: EncoderVariant, shape: DataShape) -> Self {
        Self::compose(
            preset.encoder(variant, images(shape)),
            preset.unet(),
            preset.scheduler(),
            preset.training(),
            shape,
        )
    }

    /// See [`PolicyPreset::Paper`].
    pub fn paper(variant: EncoderVariant, shape: DataShape) -> Self {
        Self::preset(PolicyPreset::Paper, variant, shape)
    }

    /// See [`PolicyPreset::Real`].
    pub fn real(variant: EncoderVariant, shape: DataShape) -> Self {
        Self::preset(PolicyPreset::Real, variant, shape)
    }

    /// See [`PolicyPreset::CpuSmall`].
    pub fn cpu_small(variant: EncoderVariant, shape: DataShape) -> Self {
        Self::preset(PolicyPreset::CpuSmall, variant, shape)
    }

    /// To 2, T 16, Ta 8 (Diffusion Policy's) around the parts.
    fn compose(
        encoder: EncoderConfig,
        unet: UnetArchitecture,
        scheduler: SchedulerConfig,
        training: TrainingConfig,
        shape: DataShape,
    ) -> Self {
        Self {
            encoder,
            state_dim: shape.state_dim,
            action_dim: shape.action_dim,
            obs_steps: 2,
            horizon: 16,
            action_steps: DEFAULT_ACTION_STEPS,
            unet,
            scheduler,
            training,
        }
    }

    /// The encoder variant this config names.
    pub fn variant(&self) -> EncoderVariant {
        self.encoder.variant()
    }

    /// What this policy reads from its data.
    pub fn data_shape(&self) -> DataShape {
        let images = self.encoder.images();
        DataShape {
            views: images.map_or(0, |i| i.views),
            image_size: images.map_or([0, 0], |i| i.image_size),
            state_dim: self.state_dim,
            action_dim: self.action_dim,
        }
    }

    /// G = To x (F + Ds): the UNet's global condition width.
    pub fn global_cond_dim(&self) -> usize {
        self.obs_steps * (self.encoder.feature_dim() + self.state_dim)
    }

    /// The UNet this policy implies.
    pub fn unet_config(&self) -> UnetConfig {
        self.unet
            .config(self.action_dim, self.global_cond_dim(), self.horizon)
    }

    /// Refuses impossible combinations, naming the field.
    pub fn validate(&self) -> Result<(), PolicyError> {
        if self.global_cond_dim() == 0 {
            return Err(PolicyError::config(
                "state_dim",
                "a policy without images needs a state of at least 1 dimension",
            ));
        }
        if self.obs_steps == 0 {
            return Err(PolicyError::config("obs_steps", "must be at least 1"));
        }
        if self.action_steps == 0 || self.obs_steps - 1 + self.action_steps > self.horizon {
            return Err(PolicyError::config(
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
        self.unet_config().validate()?;
        self.scheduler.validate()?;
        self.training.validate()?;
        Ok(())
    }
}

fn images(shape: DataShape) -> ImageConfig {
    ImageConfig::new(shape.views, shape.image_size)
}

#[cfg(test)]
mod tests {
    use super::*;

    const STEREO_64: DataShape = DataShape {
        views: 1,
        image_size: [64, 64],
        state_dim: 9,
        action_dim: 10,
    };

    #[test]
    fn each_preset_composes_its_own_parts() {
        let paper = PolicyConfig::paper(EncoderVariant::Stereo, STEREO_64);
        assert_eq!(paper.unet, UnetArchitecture::paper());
        assert_eq!(paper.training, TrainingConfig::diffusion_policy());
        assert_eq!(paper.scheduler, SchedulerConfig::ddpm());
        assert_eq!(
            paper.encoder,
            EncoderConfig::paper(EncoderVariant::Stereo, images(STEREO_64))
        );
        let real = PolicyConfig::real(EncoderVariant::Stereo, STEREO_64);
        assert_eq!(real.unet, UnetArchitecture::real());
        assert_eq!(real.encoder, paper.encoder);
        let small = PolicyConfig::cpu_small(EncoderVariant::Rgb, STEREO_64);
        assert_eq!(small.unet, UnetArchitecture::cpu_small());
        assert_eq!(small.training, TrainingConfig::cpu_small());
        assert_eq!(small.scheduler.prediction_type, PredictionType::Sample);
        for config in [paper, real, small] {
            config.validate().unwrap();
            assert_eq!(config.data_shape(), STEREO_64);
        }
    }

    #[test]
    fn invalid_config_names_the_field() {
        let mut config = PolicyConfig::cpu_small(EncoderVariant::Stereo, STEREO_64);
        config.training.batch_size = 0;
        let err = config.validate().unwrap_err().to_string();
        assert!(
            err.starts_with("invalid config") && err.contains("training.batch_size"),
            "{err}"
        );
        let config = PolicyConfig::cpu_small(
            EncoderVariant::Rgb,
            DataShape {
                views: 0,
                ..STEREO_64
            },
        );
        let err = config.validate().unwrap_err().to_string();
        assert!(err.contains("encoder.images.views"), "{err}");
    }
}
