//! Conv1d as one matrix product (im2col), for the UNet's stride-1 "same" convolutions.
//!
//! burn Flex's conv1d runs as a direct conv3d loop, which at batch 1 with the paper's 2048
//! channels leaves most of a denoising step outside GEMM. Unfolding the input to
//! (C_in*K, B*T) and multiplying by the weight viewed as (C_out, C_in*K) reads each weight once,
//! through the GEMM kernels.

use burn::nn::conv::Conv1d;
use burn::prelude::*;

/// `conv` (stride 1, dilation 1, groups 1, symmetric padding `pad`) applied to x (B, C_in, T)
/// -> (B, C_out, T).
pub fn conv1d_same(conv: &Conv1d, x: Tensor<3>, pad: usize) -> Tensor<3> {
    let [b, c, t] = x.dims();
    let weight = conv.weight.val();
    let [c_out, _, k] = weight.dims();
    let device = x.device();
    let padded = if pad > 0 {
        let zeros = Tensor::<3>::zeros([b, c, pad], &device).cast(x.dtype());
        Tensor::cat(vec![zeros.clone(), x, zeros], 2)
    } else {
        x
    };
    // (B, C, K, T): tap j of output position i reads padded[.., i + j]
    let taps: Vec<Tensor<3>> = (0..k)
        .map(|j| padded.clone().slice([0..b, 0..c, j..j + t]))
        .collect();
    let columns = Tensor::stack::<4>(taps, 2)
        .reshape([b, c * k, t])
        .swap_dims(0, 1)
        .reshape([c * k, b * t]);
    // (C_out, C*K) @ (C*K, B*T) -> (C_out, B, T) -> (B, C_out, T)
    let mut out = weight
        .reshape([c_out, c * k])
        .matmul(columns)
        .reshape([c_out, b, t])
        .swap_dims(0, 1);
    if let Some(bias) = &conv.bias {
        out = out + bias.val().reshape([1, c_out, 1]);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::nn::PaddingConfig1d;
    use burn::nn::conv::Conv1dConfig;
    use burn::tensor::Distribution;

    #[test]
    fn equals_burns_conv1d() {
        let device = Device::flex();
        for (c_in, c_out, k, b, t) in [(6, 8, 5, 2, 7), (16, 4, 3, 1, 4), (3, 5, 1, 3, 2)] {
            let pad = k / 2;
            let conv = Conv1dConfig::new(c_in, c_out, k)
                .with_padding(PaddingConfig1d::Explicit(pad, pad))
                .init(&device);
            let x = Tensor::<3>::random([b, c_in, t], Distribution::Normal(0.0, 1.0), &device);
            let reference = conv.forward(x.clone());
            let ours = conv1d_same(&conv, x, pad);
            assert_eq!(ours.dims(), reference.dims());
            let err = (ours - reference).abs().max().into_scalar::<f32>();
            assert!(err < 1e-5, "C_in {c_in} C_out {c_out} K {k}: max error {err}");
        }
    }
}
