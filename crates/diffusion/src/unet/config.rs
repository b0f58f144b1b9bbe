//! UNet configuration: presets and validation into a model.

use burn::prelude::*;
use serde::{Deserialize, Serialize};

use super::ConditionalUnet1D;
use crate::DiffusionError;

/// The UNet's own hyperparameters: what a preset chooses. Its input and output widths (Da, G)
/// and its length (T) come from the policy it serves ([`UnetArchitecture::config`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct UnetArchitecture {
    /// Channel widths of the down levels.
    pub down_dims: Vec<usize>,
    /// Temporal conv kernel size.
    pub kernel_size: usize,
    /// GroupNorm groups of every Conv1dBlock.
    pub n_groups: usize,
    /// E: width of the sinusoidal diffusion-step embedding.
    pub step_embed_dim: usize,
}

impl UnetArchitecture {
    /// The paper's simulation setting: down_dims [512, 1024, 2048] (Diffusion Policy's default).
    pub fn paper() -> Self {
        Self::with_down_dims(vec![512, 1024, 2048])
    }

    /// The Diffusion Policy real-robot setting: [256, 512, 1024].
    pub fn real() -> Self {
        Self::with_down_dims(vec![256, 512, 1024])
    }

    /// Small enough to train on a 2-core CPU in minutes: [64, 128, 256].
    pub fn cpu_small() -> Self {
        Self::with_down_dims(vec![64, 128, 256])
    }

    /// The reference's kernel 5, 8 groups and step embedding 128 with the given widths.
    pub fn with_down_dims(down_dims: Vec<usize>) -> Self {
        Self {
            down_dims,
            kernel_size: 5,
            n_groups: 8,
            step_embed_dim: 128,
        }
    }

    /// The UNet for action chunks (B, `horizon`, `action_dim`) under a global condition (B,
    /// `global_cond_dim`).
    pub fn config(&self, action_dim: usize, global_cond_dim: usize, horizon: usize) -> UnetConfig {
        UnetConfig {
            action_dim,
            global_cond_dim,
            horizon,
            architecture: self.clone(),
        }
    }
}

/// Configuration of a [`ConditionalUnet1D`]: its architecture and the widths it reads.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct UnetConfig {
    /// Da: action dimension (input and output channels).
    pub action_dim: usize,
    /// G: global condition dimension (obs features of To steps, concatenated).
    pub global_cond_dim: usize,
    /// T: prediction horizon; must be divisible by 2^(levels-1).
    pub horizon: usize,
    pub architecture: UnetArchitecture,
}

impl UnetConfig {
    /// FiLM input width: step embedding plus global condition.
    pub fn cond_dim(&self) -> usize {
        self.architecture.step_embed_dim + self.global_cond_dim
    }

    /// Refuses configurations that cannot run, naming the field.
    pub fn validate(&self) -> Result<(), DiffusionError> {
        let UnetArchitecture {
            down_dims,
            kernel_size,
            n_groups,
            step_embed_dim,
        } = &self.architecture;
        let (kernel_size, n_groups, step_embed_dim) = (*kernel_size, *n_groups, *step_embed_dim);
        if self.action_dim == 0 {
            return Err(DiffusionError::config("action_dim", "must be at least 1"));
        }
        if down_dims.is_empty() {
            return Err(DiffusionError::config(
                "down_dims",
                "must name at least one level",
            ));
        }
        if let Some(&c) = down_dims
            .iter()
            .find(|&&c| n_groups == 0 || !c.is_multiple_of(n_groups))
        {
            return Err(DiffusionError::config(
                "down_dims",
                format!("width {c} is not divisible by n_groups = {n_groups}"),
            ));
        }
        if !down_dims[0].is_multiple_of(8) {
            return Err(DiffusionError::config(
                "down_dims",
                format!(
                    "the first width {} must be divisible by 8 (the final block's groups)",
                    down_dims[0]
                ),
            ));
        }
        let factor = 1usize << (down_dims.len() - 1);
        if self.horizon == 0 || !self.horizon.is_multiple_of(factor) {
            return Err(DiffusionError::config(
                "horizon",
                format!(
                    "{} is not a positive multiple of 2^(levels-1) = {factor} for {} levels",
                    self.horizon,
                    down_dims.len()
                ),
            ));
        }
        if kernel_size.is_multiple_of(2) {
            return Err(DiffusionError::config(
                "kernel_size",
                format!("{} must be odd (same-length padding)", kernel_size),
            ));
        }
        if step_embed_dim < 4 || !step_embed_dim.is_multiple_of(2) {
            return Err(DiffusionError::config(
                "step_embed_dim",
                format!("{} must be even and at least 4", step_embed_dim),
            ));
        }
        Ok(())
    }

    /// Validates and builds the model with freshly initialised weights on `device`.
    pub fn init(&self, device: &Device) -> Result<ConditionalUnet1D, DiffusionError> {
        self.validate()?;
        Ok(ConditionalUnet1D::new(self, device))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn refuses_horizon_not_divisible() {
        let mut config = UnetArchitecture::cpu_small().config(2, 8, 10);
        let err = config.validate().unwrap_err().to_string();
        assert!(err.contains("horizon"), "{err}");
        config.horizon = 12;
        assert!(config.validate().is_ok());
    }

    #[test]
    fn refuses_zero_action_dim_and_bad_groups() {
        let config = UnetArchitecture::cpu_small().config(0, 8, 16);
        assert!(config.validate().unwrap_err().to_string().contains("action_dim"));
        let config = UnetArchitecture::with_down_dims(vec![60, 128]).config(2, 8, 16);
        assert!(config.validate().unwrap_err().to_string().contains("down_dims"));
    }
}
