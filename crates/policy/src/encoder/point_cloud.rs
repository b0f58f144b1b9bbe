//! The point-cloud baselines (PCD-PointNet, PCD-DP3): per step, the left depth of every
//! calibrated view back-projected to the world and fused into one cloud
//! ([`sp_data::point_cloud::fused_cloud`]: cropped to the workspace, farthest-point sampled),
//! then a PointNet. The cloud is built on the CPU from the depth the policy is given, so
//! training, evaluation and serving build it alike from depth and calibration.

use burn::prelude::*;
use sp_data::point_cloud::{ColouredPoint, DepthView, fused_cloud};
use sp_vision::PointNet;

use super::crop::Crop;
use super::{ObsEncoder, PointCloudEncoderConfig};
use crate::ViewFrames;

/// One camera's depths (B*To*H*W, metres) and, with colour, its pixels' RGB in [0, 1].
type CameraPixels = (Vec<f32>, Option<Vec<[f32; 3]>>);

#[derive(Module, Debug)]
pub struct PointCloudEncoder {
    pub net: PointNet,
    #[module(skip)]
    config: PointCloudEncoderConfig,
}

impl PointCloudEncoder {
    /// From a config that `EncoderConfig::validate` accepted.
    pub fn new(config: &PointCloudEncoderConfig, device: &Device) -> Self {
        Self {
            net: config.net.init(device),
            config: config.clone(),
        }
    }

    /// The fused clouds of every step: views (each (B, To, ...)) -> (B*To, N, C), C = 3 (xyz)
    /// or 6 (xyz, rgb in [0, 1]).
    pub fn clouds(&self, views: &[ViewFrames]) -> Tensor<3> {
        let c = &self.config;
        let [b, to, _, h, w] = views[0].left.dims();
        let device = views[0].left.device();
        let pixels = h * w;
        let host = |t: Tensor<4>| t.into_data().try_to_vec::<f32>().unwrap_or_default();
        let inputs: Vec<CameraPixels> = c
            .cameras
            .iter()
            .map(|cam| {
                let frames = &views[cam.view];
                let depth = frames
                    .depth
                    .clone()
                    .unwrap_or_else(|| unreachable!("the policy checks that every view has depth"));
                let colour = c.colour().then(|| {
                    let chw = host(frames.left.clone().reshape([b * to, 3, h, w]));
                    (0..b * to * pixels)
                        .map(|i| {
                            let (n, p) = (i / pixels, i % pixels);
                            std::array::from_fn(|k| (chw[(n * 3 + k) * pixels + p] + 1.0) / 2.0)
                        })
                        .collect()
                });
                (host(depth), colour)
            })
            .collect();
        let channels = c.net.in_channels;
        let mut out = Vec::with_capacity(b * to * c.points * channels);
        for n in 0..b * to {
            let depth_views: Vec<DepthView> = c
                .cameras
                .iter()
                .zip(&inputs)
                .map(|(cam, (depth, colour))| DepthView {
                    depth: &depth[n * pixels..(n + 1) * pixels],
                    rgb: colour.as_ref().map(|rgb| &rgb[n * pixels..(n + 1) * pixels]),
                    width: w,
                    camera: cam.camera,
                })
                .collect();
            let cloud = fused_cloud(&depth_views, &c.bounds, c.points);
            push_padded(&cloud, c.points, channels, &mut out);
        }
        Tensor::from_data(TensorData::new(out, [b * to, c.points, channels]), &device)
    }
}

/// `cloud` as `count` rows of `channels` (xyz, then rgb when 6), its points repeated in order
/// when it has fewer; zeros when it is empty.
fn push_padded(cloud: &[ColouredPoint], count: usize, channels: usize, out: &mut Vec<f32>) {
    for i in 0..count {
        match cloud.get(i % cloud.len().max(1)) {
            Some(p) => {
                out.extend(p.xyz.map(|x| x as f32));
                if channels == 6 {
                    out.extend(p.rgb);
                }
            }
            None => out.extend(std::iter::repeat_n(0.0, channels)),
        }
    }
}

impl ObsEncoder for PointCloudEncoder {
    /// Clouds are not cropped: the workspace crop of the cloud stands in for the image crop.
    fn encode(&self, views: &[ViewFrames], _crop: &mut Crop<'_>) -> Tensor<3> {
        let [b, to, _, _, _] = views[0].left.dims();
        // (B*To, N, C) -> (B*To, out) -> (B, To, out)
        let z = self.net.forward(self.clouds(views));
        z.reshape([b, to, self.config.net.out_dim])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn short_clouds_repeat_their_points_and_empty_ones_are_zero() {
        let point = |x: f64| ColouredPoint {
            xyz: [x, 0.0, 0.0],
            rgb: [0.5; 3],
        };
        let mut out = Vec::new();
        push_padded(&[point(1.0), point(2.0)], 3, 3, &mut out);
        assert_eq!(out, [1.0, 0.0, 0.0, 2.0, 0.0, 0.0, 1.0, 0.0, 0.0]);
        out.clear();
        push_padded(&[point(1.0)], 1, 6, &mut out);
        assert_eq!(out, [1.0, 0.0, 0.0, 0.5, 0.5, 0.5]);
        out.clear();
        push_padded(&[], 2, 3, &mut out);
        assert_eq!(out, [0.0; 6]);
    }
}
