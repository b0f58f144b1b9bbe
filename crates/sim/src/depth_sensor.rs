//! Depth as a depth camera gives it, applied to the rendered (perfect) z-depth of every
//! observation: the error model of active-stereo sensors such as the Intel RealSense D435,
//! whose published parameters [`SensorParams::D435`] holds.
//!
//! - Range: no return nearer than the sensor's minimum depth or beyond its range.
//! - Noise: Gaussian, RMS growing with the square of depth, `z^2 * subpixel / (f * b)` (the
//!   stereo depth-error formula of Intel's depth-tuning white paper), with the sensor's own
//!   focal length and baseline, not the simulated camera's.
//! - Edges: pixels next to a depth discontinuity (flying pixels, the occlusion band of a stereo
//!   sensor) are dropped with a stated probability.
//!
//! Not modelled yet: holes on transparent and specular surfaces (they need material variants of
//! the tasks), the occlusion band's side, temporal noise correlation.

use rand::Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

/// Which depth the observations carry.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DepthModel {
    /// The renderer's z-depth (to float precision).
    #[default]
    Perfect,
    /// [`SensorParams::D435`] applied to it.
    Sensor,
}

impl std::fmt::Display for DepthModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Perfect => "perfect",
            Self::Sensor => "sensor",
        })
    }
}

/// An active-stereo depth sensor's error model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorParams {
    /// Nearest valid depth (metres).
    pub min_depth_m: f32,
    /// Farthest returned depth (metres).
    pub max_depth_m: f32,
    /// The sensor's own stereo baseline (metres) and focal length (pixels).
    pub baseline_m: f32,
    pub focal_px: f32,
    /// RMS disparity error (pixels).
    pub subpixel_rms: f32,
    /// Neighbours differing by more than max(edge_jump_m, edge_jump_rel * z) make an edge.
    pub edge_jump_m: f32,
    pub edge_jump_rel: f32,
    /// Probability that an edge pixel has no return.
    pub edge_dropout: f64,
}

impl SensorParams {
    /// Intel RealSense D435 at 848x480 (its recommended depth resolution): 50 mm baseline, 87 deg
    /// horizontal depth field of view (f = 424 / tan(43.5 deg) = 447 px), 0.08 px subpixel RMS
    /// (Intel's typical figure), minimum depth 0.28 m (datasheet, at full resolution), 3 m the
    /// end of its ideal range. Edge dropout (half of the pixels within one pixel of a jump of
    /// 2 cm or 3%) is ours, sized to the flying-pixel bands seen on D4xx depth.
    pub const D435: Self = Self {
        min_depth_m: 0.28,
        max_depth_m: 3.0,
        baseline_m: 0.050,
        focal_px: 447.0,
        subpixel_rms: 0.08,
        edge_jump_m: 0.02,
        edge_jump_rel: 0.03,
        edge_dropout: 0.5,
    };

    /// RMS depth error at depth `z` (metres).
    pub fn rms_at(&self, z: f32) -> f32 {
        z * z * self.subpixel_rms / (self.focal_px * self.baseline_m)
    }

    /// The sensor's reading of a perfect (H * W, row-major, width `width`) z-depth image:
    /// 0 where it has no return.
    pub fn apply(&self, depth: &[f32], width: usize, rng: &mut impl Rng) -> Vec<f32> {
        let valid = |z: f32| z.is_finite() && z > 0.0;
        let height = depth.len() / width.max(1);
        let at = |x: usize, y: usize| depth[y * width + x];
        depth
            .iter()
            .enumerate()
            .map(|(i, &z)| {
                if !valid(z) || z < self.min_depth_m || z > self.max_depth_m {
                    return 0.0;
                }
                let (x, y) = (i % width, i / width);
                let jump = self.edge_jump_m.max(self.edge_jump_rel * z);
                let neighbours = [
                    (x > 0).then(|| at(x - 1, y)),
                    (x + 1 < width).then(|| at(x + 1, y)),
                    (y > 0).then(|| at(x, y - 1)),
                    (y + 1 < height).then(|| at(x, y + 1)),
                ];
                let edge = neighbours
                    .into_iter()
                    .flatten()
                    .any(|n| !valid(n) || (n - z).abs() > jump);
                if edge && rng.random_bool(self.edge_dropout) {
                    return 0.0;
                }
                let noise = Normal::new(0.0, self.rms_at(z)).map_or(0.0, |n| n.sample(rng));
                (z + noise).max(0.0)
            })
            .collect()
    }
}

impl DepthModel {
    /// The depth this model reports for a rendered z-depth image.
    pub fn apply(self, depth: &[f32], width: usize, rng: &mut impl Rng) -> Vec<f32> {
        match self {
            Self::Perfect => depth.to_vec(),
            Self::Sensor => SensorParams::D435.apply(depth, width, rng),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn noise_grows_with_the_square_of_depth() {
        let sensor = SensorParams::D435;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        // Flat walls inside the range have no edges (the image border is none: only a
        // neighbouring pixel without a return or at another depth makes one).
        let rms = |z: f32, rng: &mut rand_chacha::ChaCha8Rng| {
            let wall = vec![z; 64 * 64];
            let read = sensor.apply(&wall, 64, rng);
            (read.iter().map(|r| (r - z).powi(2)).sum::<f32>() / read.len() as f32).sqrt()
        };
        let (near, far) = (rms(0.5, &mut rng), rms(2.0, &mut rng));
        // 0.5 m: 0.25 * 0.08 / 22.35 = 0.89 mm; 2 m: 14.3 mm.
        assert!(
            (near / sensor.rms_at(0.5) - 1.0).abs() < 0.05,
            "rms {near} at 0.5 m"
        );
        assert!((far / sensor.rms_at(2.0) - 1.0).abs() < 0.05, "rms {far} at 2 m");
        assert!((far / near - 16.0).abs() < 1.5, "ratio {}", far / near);
    }

    #[test]
    fn out_of_range_and_edge_pixels_lose_their_return() {
        let sensor = SensorParams::D435;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        // Left half at 0.5 m, right half at 0.8 m: one jump between columns 31 and 32.
        let (w, h) = (64, 64);
        let depth: Vec<f32> = (0..w * h).map(|i| if i % w < 32 { 0.5 } else { 0.8 }).collect();
        let read = sensor.apply(&depth, w, &mut rng);
        let lost = |cols: std::ops::Range<usize>| {
            let pixels: Vec<f32> = (0..h)
                .flat_map(|y| cols.clone().map(move |x| y * w + x))
                .map(|i| read[i])
                .collect();
            pixels.iter().filter(|r| **r == 0.0).count() as f64 / pixels.len() as f64
        };
        let at_edge = lost(31..33);
        assert!((at_edge - 0.5).abs() < 0.15, "edge columns lost {at_edge}");
        assert_eq!(lost(0..30), 0.0, "flat regions keep their return");
        // Nearer than the minimum depth, beyond the range, and no hit: no return.
        let read = sensor.apply(&[0.1, 5.0, f32::INFINITY, 0.0], 4, &mut rng);
        assert_eq!(read, [0.0; 4]);
        // Perfect depth is the rendered depth.
        assert_eq!(DepthModel::Perfect.apply(&depth, w, &mut rng), depth);
    }
}
