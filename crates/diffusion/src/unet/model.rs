//! The ConditionalUnet1D module, its FiLM cache and its parameter counts.

use burn::nn::PaddingConfig1d;
use burn::nn::conv::{Conv1d, Conv1dConfig, ConvTranspose1d, ConvTranspose1dConfig};
use burn::prelude::*;
use burn::tensor::activation::mish;
use serde::Serialize;

use super::{Conv1dBlock, FilmResidualBlock, StepEncoder, UnetConfig};
use crate::DiffusionError;

/// One down level: two residual blocks, then a stride-2 conv (absent at the last level).
#[derive(Module, Debug)]
pub struct DownLevel {
    pub res1: FilmResidualBlock,
    pub res2: FilmResidualBlock,
    /// Conv1d(C, C, k=3, s=2, p=1): (B, C, T) -> (B, C, T/2)
    pub downsample: Option<Conv1d>,
}

/// One up level: two residual blocks on [x, skip], then ConvTranspose1d(k=4, s=2, p=1).
#[derive(Module, Debug)]
pub struct UpLevel {
    pub res1: FilmResidualBlock,
    pub res2: FilmResidualBlock,
    /// (B, C, T) -> (B, C, 2T)
    pub upsample: ConvTranspose1d,
}

/// The Diffusion Policy temporal UNet. See the module docs for the architecture.
#[derive(Module, Debug)]
pub struct ConditionalUnet1D {
    pub diffusion_step_encoder: StepEncoder,
    pub down_modules: Vec<DownLevel>,
    pub mid_modules: Vec<FilmResidualBlock>,
    pub up_modules: Vec<UpLevel>,
    pub final_block: Conv1dBlock,
    /// 1x1 conv to Da.
    pub final_conv: Conv1d,
    #[module(skip)]
    config: UnetConfig,
}

/// The observation half of every FiLM projection, computed once per sample call
/// ([`ConditionalUnet1D::prepare_condition`]) and reused at every denoising step.
/// One (B, 2C) tensor per residual block, in traversal order (down, mid, up).
#[derive(Debug, Clone)]
pub struct FilmCache {
    observation_parts: Vec<Tensor<2>>,
}

/// Parameter counts per component, as `inspect unet` prints them.
#[derive(Debug, Clone, Serialize)]
pub struct UnetParamCounts {
    pub diffusion_step_encoder: usize,
    pub down_modules: usize,
    pub mid_modules: usize,
    pub up_modules: usize,
    pub final_conv: usize,
    pub total: usize,
}

impl ConditionalUnet1D {
    /// Builds the module; callers go through [`UnetConfig::init`], which validates first.
    pub(super) fn new(config: &UnetConfig, device: &Device) -> Self {
        let cond_dim = config.cond_dim();
        let arch = &config.architecture;
        let (k, g) = (arch.kernel_size, arch.n_groups);
        let block = |c_in, c_out| FilmResidualBlock::new(c_in, c_out, cond_dim, k, g, device);
        let mut all_dims = vec![config.action_dim];
        all_dims.extend(&arch.down_dims);
        let in_out: Vec<(usize, usize)> = all_dims.windows(2).map(|w| (w[0], w[1])).collect();
        let levels = in_out.len();

        let down_modules = in_out
            .iter()
            .enumerate()
            .map(|(i, &(c_in, c_out))| DownLevel {
                res1: block(c_in, c_out),
                res2: block(c_out, c_out),
                downsample: (i + 1 < levels).then(|| {
                    Conv1dConfig::new(c_out, c_out, 3)
                        .with_stride(2)
                        .with_padding(PaddingConfig1d::Explicit(1, 1))
                        .init(device)
                }),
            })
            .collect();
        let mid = *all_dims.last().unwrap_or(&config.action_dim);
        let mid_modules = vec![block(mid, mid), block(mid, mid)];
        // The reference iterates reversed(in_out[1:]) and upsamples at every up level.
        let up_modules = in_out[1..]
            .iter()
            .rev()
            .map(|&(c_in, c_out)| UpLevel {
                res1: block(c_out * 2, c_in),
                res2: block(c_in, c_in),
                upsample: ConvTranspose1dConfig::new([c_in, c_in], 4)
                    .with_stride(2)
                    .with_padding(1)
                    .init(device),
            })
            .collect();
        let start = arch.down_dims[0];
        Self {
            diffusion_step_encoder: StepEncoder::new(arch.step_embed_dim, device),
            down_modules,
            mid_modules,
            up_modules,
            // The reference builds its final block with the default 8 groups, whatever n_groups is.
            final_block: Conv1dBlock::new(start, start, k, 8, device),
            final_conv: Conv1dConfig::new(start, config.action_dim, 1).init(device),
            config: config.clone(),
        }
    }

    /// The configuration this model was built from.
    pub fn config(&self) -> &UnetConfig {
        &self.config
    }

    /// Checks the shapes of a call before running it.
    pub fn check_inputs(
        &self,
        sample_dims: [usize; 3],
        global_cond_dims: [usize; 2],
    ) -> Result<(), DiffusionError> {
        let c = &self.config;
        let expected_sample = [sample_dims[0], c.horizon, c.action_dim];
        if sample_dims != expected_sample {
            return Err(DiffusionError::Shape {
                name: "sample (B, T, Da)".into(),
                expected: expected_sample.to_vec(),
                found: sample_dims.to_vec(),
            });
        }
        let expected_cond = [sample_dims[0], c.global_cond_dim];
        if global_cond_dims != expected_cond {
            return Err(DiffusionError::Shape {
                name: "global_cond (B, G)".into(),
                expected: expected_cond.to_vec(),
                found: global_cond_dims.to_vec(),
            });
        }
        Ok(())
    }

    /// The reference forward pass.
    ///
    /// sample (B, T, Da), timesteps (B), global_cond (B, G) -> predicted noise (B, T, Da)
    pub fn forward(&self, sample: Tensor<3>, timesteps: Tensor<1>, global_cond: Tensor<2>) -> Tensor<3> {
        let step = self.diffusion_step_encoder.forward(timesteps);
        // (B, E) ++ (B, G) -> (B, E + G); Mish is applied once for every block's FiLM.
        let mish_cond = mish(Tensor::cat(vec![step, global_cond], 1));
        self.run(sample, |_, block| block.film(mish_cond.clone()))
    }

    /// Precomputes the observation half of every FiLM projection. global_cond (B, G).
    pub fn prepare_condition(&self, global_cond: Tensor<2>) -> FilmCache {
        let mish_global = mish(global_cond);
        let e = self.config.architecture.step_embed_dim;
        let observation_parts = self
            .blocks()
            .map(|block| block.film_observation_part(mish_global.clone(), e))
            .collect();
        FilmCache { observation_parts }
    }

    /// Same result as [`Self::forward`], with the observation half of FiLM taken from `cache`.
    ///
    /// sample (B, T, Da), timesteps (B) -> predicted noise (B, T, Da)
    pub fn forward_cached(&self, sample: Tensor<3>, timesteps: Tensor<1>, cache: &FilmCache) -> Tensor<3> {
        let mish_step = mish(self.diffusion_step_encoder.forward(timesteps));
        self.run(sample, |i, block| {
            block.film_step_part(mish_step.clone()) + cache.observation_parts[i].clone()
        })
    }

    /// Every residual block in traversal order: down, mid, up.
    fn blocks(&self) -> impl Iterator<Item = &FilmResidualBlock> {
        let down = self.down_modules.iter().flat_map(|l| [&l.res1, &l.res2]);
        let up = self.up_modules.iter().flat_map(|l| [&l.res1, &l.res2]);
        down.chain(self.mid_modules.iter()).chain(up)
    }

    /// The UNet body; `film(i, block)` yields the FiLM parameters of the i-th block.
    fn run(
        &self,
        sample: Tensor<3>,
        mut film: impl FnMut(usize, &FilmResidualBlock) -> Tensor<2>,
    ) -> Tensor<3> {
        let mut index = 0;
        let mut apply = |block: &FilmResidualBlock, x: Tensor<3>| {
            let out = block.forward(x, film(index, block));
            index += 1;
            out
        };
        // (B, T, Da) -> (B, Da, T)
        let mut x = sample.swap_dims(1, 2);
        let mut skips = Vec::with_capacity(self.down_modules.len());
        for level in &self.down_modules {
            x = apply(&level.res1, x);
            x = apply(&level.res2, x);
            skips.push(x.clone());
            if let Some(down) = &level.downsample {
                x = down.forward(x);
            }
        }
        for block in &self.mid_modules {
            x = apply(block, x);
        }
        for level in &self.up_modules {
            let Some(skip) = skips.pop() else { break };
            x = Tensor::cat(vec![x, skip], 1);
            x = apply(&level.res1, x);
            x = apply(&level.res2, x);
            x = level.upsample.forward(x);
        }
        let x = self.final_conv.forward(self.final_block.forward(x));
        // (B, Da, T) -> (B, T, Da)
        x.swap_dims(1, 2)
    }

    /// Parameters one [`Self::forward_cached`] step reads: all of them but the observation rows
    /// of every FiLM projection, which [`Self::prepare_condition`] applied once per sample call.
    /// At batch 1 a step is bound by reading these weights from memory.
    pub fn params_read_per_cached_step(&self) -> usize {
        let e = self.config.architecture.step_embed_dim;
        let observation_rows: usize = self
            .blocks()
            .map(|block| {
                let [rows, columns] = block.cond_encoder.weight.dims();
                rows.saturating_sub(e) * columns
            })
            .sum();
        self.param_counts().total - observation_rows
    }

    /// Parameter counts per component and in total.
    pub fn param_counts(&self) -> UnetParamCounts {
        let down_modules = self.down_modules.iter().map(Module::num_params).sum();
        let mid_modules = self.mid_modules.iter().map(Module::num_params).sum();
        let up_modules = self.up_modules.iter().map(Module::num_params).sum();
        let final_conv = self.final_block.num_params() + self.final_conv.num_params();
        let diffusion_step_encoder = self.diffusion_step_encoder.num_params();
        UnetParamCounts {
            diffusion_step_encoder,
            down_modules,
            mid_modules,
            up_modules,
            final_conv,
            total: diffusion_step_encoder + down_modules + mid_modules + up_modules + final_conv,
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // a failing unwrap is a failing test
mod tests {
    use burn::module::{Module, ModuleMapper, Param};
    use burn::prelude::*;
    use burn::tensor::{DType, Distribution};

    use crate::UnetArchitecture;

    struct ToF16;
    impl ModuleMapper for ToF16 {
        fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
            param.map(|t| t.cast(DType::F16))
        }
    }

    /// No f32 constant hides inside the forward pass: with f16 weights and inputs the UNet
    /// computes in f16, close to its f32 output (half precision for GPU backends; on the CPU
    /// it is slower, see the `half_precision` example).
    #[test]
    fn runs_in_f16_close_to_f32() {
        let device = Device::flex();
        device.seed(1);
        let config = UnetArchitecture::with_down_dims(vec![16, 32]).config(3, 8, 16);
        let unet = config.init(&device).unwrap();
        let x = Tensor::<3>::random([2, 16, 3], Distribution::Normal(0.0, 1.0), &device);
        let t = Tensor::<1>::from_floats([3.0, 90.0], &device);
        let cond = Tensor::<2>::random([2, 8], Distribution::Normal(0.0, 1.0), &device);
        let exact = unet.forward(x.clone(), t.clone(), cond.clone());
        let half = unet.map(&mut ToF16);
        let out = half.forward(x.cast(DType::F16), t.cast(DType::F16), cond.cast(DType::F16));
        assert_eq!(out.dtype(), DType::F16);
        let error = (out.cast(DType::F32) - exact).abs().max().into_scalar::<f32>();
        assert!(error < 0.02, "max abs error {error}");
    }
}
