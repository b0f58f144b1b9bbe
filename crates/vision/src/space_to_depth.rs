//! A strided convolution rewritten as a stride-1 convolution over a space-to-depth input.
//!
//! ResNet's stem (7x7, stride 2, 3 input channels) is the one convolution of the network with
//! almost no input channels. burn Flex sends such a convolution down a direct (non-GEMM) path
//! that, on 128 crops of 58x58 with 16 output channels, took 194 ms forward: PyTorch does the
//! same in 18 ms, and in our training step it was a third of the backbone's time. Folding each
//! s x s block of pixels into channels turns it into a 4x4 stride-1 convolution over 12 channels,
//! which Flex runs through im2col + GEMM: 71 ms forward, 126 ms forward + backward (was 258).
//! The output is the same convolution (a unit test checks it against burn's, with gradients).
//!
//! With stride s and kernel k, kernel tap (ky, kx) = (s*qy + py, s*qx + px) reads input pixel
//! (s*(oy + qy) + py, s*(ox + qx) + px): pixel (s*i + py, s*j + px) becomes channel
//! (c, py, px) at (i, j), and the weight, zero-padded to a multiple of s, becomes a
//! ceil(k/s)-sized kernel over those channels.

use burn::nn::PaddingConfig2d;
use burn::nn::conv::Conv2d;
use burn::prelude::*;
use burn::tensor::ops::{ConvOptions, PadMode};

use crate::conv_grad::conv2d_weight;

/// `conv` (explicit padding, dilation 1, one group) applied to x (B, C_in, H, W)
/// -> (B, C_out, H_out, W_out), exactly as `conv.forward(x)`.
pub fn conv2d_space_to_depth(conv: &Conv2d, x: Tensor<4>) -> Tensor<4> {
    let [s, s_w] = conv.stride;
    let PaddingConfig2d::Explicit(top, left, bottom, right) = conv.padding else {
        panic!(
            "conv2d_space_to_depth needs explicit padding, got {:?}",
            conv.padding
        );
    };
    assert!(
        s == s_w && conv.dilation == [1, 1] && conv.groups == 1,
        "conv2d_space_to_depth needs a square stride, dilation 1 and one group"
    );
    if s == 1 {
        return crate::conv_grad::conv2d(conv, x);
    }
    let [b, c, h, w] = x.dims();
    let [k_h, k_w] = conv.kernel_size;
    let out_h = (h + top + bottom - k_h) / s + 1;
    let out_w = (w + left + right - k_w) / s + 1;
    // pad to whole s x s blocks, then (B, C, H/s, s, W/s, s) -> (B, C*s*s, H/s, W/s)
    let padded_h = (h + top + bottom).div_ceil(s) * s;
    let padded_w = (w + left + right).div_ceil(s) * s;
    let blocks = x
        .pad(
            [(top, padded_h - h - top), (left, padded_w - w - left)],
            PadMode::Constant(0.0),
        )
        .reshape([b, c, padded_h / s, s, padded_w / s, s])
        .permute([0, 1, 3, 5, 2, 4])
        .reshape([b, c * s * s, padded_h / s, padded_w / s]);
    // weight (O, C, k_h, k_w) -> (O, C*s*s, ceil(k_h/s), ceil(k_w/s)), the same block order
    let weight = conv.weight.val();
    let c_out = weight.dims()[0];
    let (q_h, q_w) = (k_h.div_ceil(s), k_w.div_ceil(s));
    let weight = weight
        .pad([(0, q_h * s - k_h), (0, q_w * s - k_w)], PadMode::Constant(0.0))
        .reshape([c_out, c, q_h, s, q_w, s])
        .permute([0, 1, 3, 5, 2, 4])
        .reshape([c_out, c * s * s, q_h, q_w]);
    let mut out = conv2d_weight(blocks, weight, ConvOptions::new([1, 1], [0, 0], [1, 1], 1));
    if let Some(bias) = &conv.bias {
        out = out + bias.val().reshape([1, c_out, 1, 1]);
    }
    // whole blocks can add one output row or column past the strided convolution's
    out.slice([0..b, 0..c_out, 0..out_h, 0..out_w])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn equals_the_strided_convolution_and_its_gradients() {
        // the ResNet stem, odd sides, a kernel smaller than the stride's blocks, a stride of 3
        let cases = [
            (3, 16, 7, 2, 3, 58, 58, false),
            (3, 8, 7, 2, 3, 13, 10, true),
            (2, 4, 3, 2, 1, 9, 8, true),
            (1, 3, 5, 3, 2, 11, 7, false),
        ];
        crate::conv_grad::check::against_burn(conv2d_space_to_depth, &cases, 2, 3);
    }
}
