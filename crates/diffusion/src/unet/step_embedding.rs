//! Diffusion-step embedding: sinusoidal features followed by an MLP.

use burn::nn::{Linear, LinearConfig};
use burn::prelude::*;
use burn::tensor::DType;
use burn::tensor::activation::mish;

/// Sinusoidal embedding of (fractional) timesteps, sin then cos, as in the reference
/// `SinusoidalPosEmb`: f_i = exp(-i ln(10000) / (half - 1)).
///
/// Computed in f32 (steps up to 1000 radians need it) and returned in the timesteps' dtype.
///
/// timesteps (B) -> (B, dim)
pub fn sinusoidal_embedding(timesteps: Tensor<1>, dim: usize) -> Tensor<2> {
    let half = dim / 2;
    let device = timesteps.device();
    let dtype = timesteps.dtype();
    let scale = (10000f64).ln() / (half as f64 - 1.0);
    let freqs: Vec<f32> = (0..half).map(|i| (-(i as f64) * scale).exp() as f32).collect();
    let freqs = Tensor::<1>::from_floats(freqs.as_slice(), &device).unsqueeze_dim::<2>(0);
    // (B) -> (B, 1) * (1, half) -> (B, half)
    let args = timesteps.cast(DType::F32).unsqueeze_dim::<2>(1).matmul(freqs);
    Tensor::cat(vec![args.clone().sin(), args.cos()], 1).cast(dtype)
}

/// Sinusoidal features -> Linear(E, 4E) -> Mish -> Linear(4E, E).
#[derive(Module, Debug)]
pub struct StepEncoder {
    pub linear_in: Linear,
    pub linear_out: Linear,
    #[module(skip)]
    embed_dim: usize,
}

impl StepEncoder {
    pub fn new(embed_dim: usize, device: &Device) -> Self {
        Self {
            linear_in: LinearConfig::new(embed_dim, embed_dim * 4).init(device),
            linear_out: LinearConfig::new(embed_dim * 4, embed_dim).init(device),
            embed_dim,
        }
    }

    /// timesteps (B) -> step features (B, E)
    pub fn forward(&self, timesteps: Tensor<1>) -> Tensor<2> {
        let x = sinusoidal_embedding(timesteps, self.embed_dim);
        self.linear_out.forward(mish(self.linear_in.forward(x)))
    }
}
