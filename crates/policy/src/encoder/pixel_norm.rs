//! A per-channel affine on camera pixels before a backbone: how imported policies see the
//! normalisation they were trained with (LeRobot: per-channel mean and std on [0, 1] pixels,
//! ImageNet's by default). Policies trained here read [-1, 1] pixels as they are.

use burn::prelude::*;
use serde::{Deserialize, Serialize};

/// z = x * scale[c] + offset[c] on pixels x in [-1, 1], per RGB channel c.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PixelNorm {
    pub scale: [f32; 3],
    pub offset: [f32; 3],
}

impl PixelNorm {
    /// `(p - mean) / (std + eps)` on p = (x + 1) / 2 in [0, 1], written on x.
    pub fn mean_std_of_unit_pixels(mean: [f32; 3], std: [f32; 3], eps: f32) -> Self {
        let denom = |c: usize| std[c] + eps;
        Self {
            scale: std::array::from_fn(|c| 0.5 / denom(c)),
            offset: std::array::from_fn(|c| (0.5 - mean[c]) / denom(c)),
        }
    }

    /// `p * scale + offset` on p = (x + 1) / 2 in [0, 1], written on x (Diffusion Policy's
    /// per-key normalizer of [0, 1] pixels; scale 2 and offset -1 is the identity on x).
    pub fn affine_of_unit_pixels(scale: [f32; 3], offset: [f32; 3]) -> Self {
        Self {
            scale: scale.map(|s| s / 2.0),
            offset: std::array::from_fn(|c| scale[c] / 2.0 + offset[c]),
        }
    }

    /// images (N, 3, H, W) -> (N, 3, H, W)
    pub fn apply(&self, images: Tensor<4>) -> Tensor<4> {
        let device = images.device();
        let channel = |v: &[f32; 3]| Tensor::<1>::from_floats(v.as_slice(), &device).reshape([1, 3, 1, 1]);
        images * channel(&self.scale) + channel(&self.offset)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dps_image_range_normalizer_is_the_identity() {
        let norm = PixelNorm::affine_of_unit_pixels([2.0; 3], [-1.0; 3]);
        assert_eq!(norm.scale, [1.0; 3]);
        assert_eq!(norm.offset, [0.0; 3]);
    }

    #[test]
    fn matches_mean_std_on_unit_pixels() {
        let (mean, std) = ([0.485, 0.456, 0.406], [0.229, 0.224, 0.225]);
        let norm = PixelNorm::mean_std_of_unit_pixels(mean, std, 1e-8);
        let device = Device::flex();
        // One pixel per channel: u8 values 0, 128, 255 as [-1, 1] pixels.
        let u = [0.0f32, 128.0, 255.0];
        let x: Vec<f32> = u.iter().map(|u| u / 127.5 - 1.0).collect();
        let z = norm
            .apply(Tensor::<4>::from_data(TensorData::new(x, [1, 3, 1, 1]), &device))
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        for c in 0..3 {
            let expected = (u[c] / 255.0 - mean[c]) / (std[c] + 1e-8);
            assert!(
                (z[c] - expected).abs() < 1e-6,
                "channel {c}: {} vs {expected}",
                z[c]
            );
        }
    }
}
