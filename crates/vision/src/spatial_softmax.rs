//! Spatial softmax keypoints (Levine et al. 2016), as robomimic's `SpatialSoftmax` with a fixed
//! temperature of 1: a 1x1 conv to K keypoint maps, softmax over pixels, and the expected x and
//! y on a [-1, 1] grid.

use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::prelude::*;
use burn::tensor::activation::softmax;

use crate::conv_grad::conv2d;

#[derive(Module, Debug)]
pub struct SpatialSoftmax {
    /// Conv2d(C, K, 1).
    pub keypoints: Conv2d,
}

impl SpatialSoftmax {
    pub fn new(channels: usize, keypoints: usize, device: &Device) -> Self {
        Self {
            keypoints: Conv2dConfig::new([channels, keypoints], [1, 1]).init(device),
        }
    }

    /// (B, C, H, W) -> (B, 2K) as [x_0, y_0, x_1, y_1, ...]
    pub fn forward(&self, x: Tensor<4>) -> Tensor<2> {
        let device = x.device();
        let logits = conv2d(&self.keypoints, x);
        let [b, k, h, w] = logits.dims();
        // (B, K, H, W) -> (B*K, H*W)
        let attention = softmax(logits.reshape([b * k, h * w]), 1);
        let lin = |n: usize| -> Vec<f32> {
            (0..n)
                .map(|i| {
                    if n == 1 {
                        -1.0
                    } else {
                        -1.0 + 2.0 * i as f32 / (n - 1) as f32
                    }
                })
                .collect()
        };
        let (xs, ys) = (lin(w), lin(h));
        let pos_x: Vec<f32> = (0..h * w).map(|p| xs[p % w]).collect();
        let pos_y: Vec<f32> = (0..h * w).map(|p| ys[p / w]).collect();
        let grid = |v: Vec<f32>| Tensor::<1>::from_floats(v.as_slice(), &device).reshape([h * w, 1]);
        // (B*K, H*W) x (H*W, 1) -> (B*K, 1)
        let ex = attention.clone().matmul(grid(pos_x));
        let ey = attention.matmul(grid(pos_y));
        Tensor::cat(vec![ex, ey], 1).reshape([b, 2 * k])
    }
}
