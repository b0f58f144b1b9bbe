//! UNet configuration: presets and validation into a model.

use burn::prelude::*;
use serde::{Deserialize, Serialize};

use super::ConditionalUnet1D;
use crate::DiffusionError;

/// Named channel widths of the UNet levels.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum UnetPreset {
    /// The paper's simulation setting: down_dims [512, 1024, 2048].
    Paper,
    /// The Diffusion Policy real-robot setting: [256, 512, 1024].
    Real,
    /// Small enough to train on a 2-core CPU in minutes: [64, 128, 256].
    CpuSmall,
}

impl UnetPreset {
    /// Channel widths of the down levels.
    pub fn down_dims(self) -> Vec<usize> {
        match self {
            Self::Paper => vec![512, 1024, 2048],
            Self::Real => vec![256, 512, 1024],
            Self::CpuSmall => vec![64, 128, 256],
        }
    }
}

/// Configuration of a [`ConditionalUnet1D`]. Field defaults are the Diffusion Policy values.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct UnetConfig {
    /// Da: action dimension (input and output channels).
    pub action_dim: usize,
    /// G: global condition dimension (obs features of To steps, concatenated).
    pub global_cond_dim: usize,
    /// T: prediction horizon; must be divisible by 2^(levels-1).
    #[serde(default = "default_horizon")]
    pub horizon: usize,
    /// Channel widths of the down levels.
    pub down_dims: Vec<usize>,
    /// Temporal conv kernel size.
    #[serde(default = "default_kernel_size")]
    pub kernel_size: usize,
    /// GroupNorm groups of every Conv1dBlock.
    #[serde(default = "default_n_groups")]
    pub n_groups: usize,
    /// Width of the sinusoidal diffusion-step embedding.
    #[serde(default = "default_step_embed_dim")]
    pub step_embed_dim: usize,
}

fn default_horizon() -> usize {
    16
}
fn default_kernel_size() -> usize {
    5
}
fn default_n_groups() -> usize {
    8
}
fn default_step_embed_dim() -> usize {
    128
}

impl UnetConfig {
    /// A preset with the reference defaults (horizon 16, kernel 5, 8 groups, step embed 128).
    pub fn preset(preset: UnetPreset, action_dim: usize, global_cond_dim: usize) -> Self {
        Self {
            action_dim,
            global_cond_dim,
            horizon: default_horizon(),
            down_dims: preset.down_dims(),
            kernel_size: default_kernel_size(),
            n_groups: default_n_groups(),
            step_embed_dim: default_step_embed_dim(),
        }
    }

    /// The paper preset, [512, 1024, 2048].
    pub fn paper(action_dim: usize, global_cond_dim: usize) -> Self {
        Self::preset(UnetPreset::Paper, action_dim, global_cond_dim)
    }

    /// The `cpu-small` preset, [64, 128, 256].
    pub fn cpu_small(action_dim: usize, global_cond_dim: usize) -> Self {
        Self::preset(UnetPreset::CpuSmall, action_dim, global_cond_dim)
    }

    /// FiLM input width: step embedding plus global condition.
    pub fn cond_dim(&self) -> usize {
        self.step_embed_dim + self.global_cond_dim
    }

    /// Refuses configurations that cannot run, naming the field.
    pub fn validate(&self) -> Result<(), DiffusionError> {
        if self.action_dim == 0 {
            return Err(DiffusionError::config("action_dim", "must be at least 1"));
        }
        if self.down_dims.is_empty() {
            return Err(DiffusionError::config(
                "down_dims",
                "must name at least one level",
            ));
        }
        if let Some(&c) = self
            .down_dims
            .iter()
            .find(|&&c| self.n_groups == 0 || !c.is_multiple_of(self.n_groups))
        {
            return Err(DiffusionError::config(
                "down_dims",
                format!("width {c} is not divisible by n_groups = {}", self.n_groups),
            ));
        }
        if !self.down_dims[0].is_multiple_of(8) {
            return Err(DiffusionError::config(
                "down_dims",
                format!(
                    "the first width {} must be divisible by 8 (the final block's groups)",
                    self.down_dims[0]
                ),
            ));
        }
        let factor = 1usize << (self.down_dims.len() - 1);
        if self.horizon == 0 || !self.horizon.is_multiple_of(factor) {
            return Err(DiffusionError::config(
                "horizon",
                format!(
                    "{} is not a positive multiple of 2^(levels-1) = {factor} for {} levels",
                    self.horizon,
                    self.down_dims.len()
                ),
            ));
        }
        if self.kernel_size.is_multiple_of(2) {
            return Err(DiffusionError::config(
                "kernel_size",
                format!("{} must be odd (same-length padding)", self.kernel_size),
            ));
        }
        if self.step_embed_dim < 4 || !self.step_embed_dim.is_multiple_of(2) {
            return Err(DiffusionError::config(
                "step_embed_dim",
                format!("{} must be even and at least 4", self.step_embed_dim),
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
        let mut config = UnetConfig::cpu_small(2, 8);
        config.horizon = 10;
        let err = config.validate().unwrap_err().to_string();
        assert!(err.contains("horizon"), "{err}");
        config.horizon = 12;
        assert!(config.validate().is_ok());
    }

    #[test]
    fn refuses_zero_action_dim_and_bad_groups() {
        let config = UnetConfig::cpu_small(0, 8);
        assert!(config.validate().unwrap_err().to_string().contains("action_dim"));
        let mut config = UnetConfig::cpu_small(2, 8);
        config.down_dims = vec![60, 128];
        assert!(config.validate().unwrap_err().to_string().contains("down_dims"));
    }
}
