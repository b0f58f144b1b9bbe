//! Per-feature statistics as LeRobot's stats.json stores them.

use serde::{Deserialize, Serialize};

/// Statistics of a vector feature, per dimension.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FeatureStats {
    pub min: Vec<f64>,
    pub max: Vec<f64>,
    pub mean: Vec<f64>,
    pub std: Vec<f64>,
    pub count: Vec<u64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub q01: Option<Vec<f64>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub q10: Option<Vec<f64>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub q50: Option<Vec<f64>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub q90: Option<Vec<f64>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub q99: Option<Vec<f64>>,
}

impl FeatureStats {
    /// Statistics of `rows` (each of length `dim`), quantiles included.
    pub fn of_vectors<'a>(rows: impl Iterator<Item = &'a [f32]>, dim: usize) -> Self {
        let mut columns: Vec<Vec<f64>> = vec![Vec::new(); dim];
        for row in rows {
            for (c, &v) in columns.iter_mut().zip(row) {
                c.push(f64::from(v));
            }
        }
        for c in &mut columns {
            c.sort_by(f64::total_cmp);
        }
        let per = |f: &dyn Fn(&[f64]) -> f64| columns.iter().map(|c| f(c)).collect::<Vec<f64>>();
        let mean = |c: &[f64]| c.iter().sum::<f64>() / c.len().max(1) as f64;
        let quantile = |q: f64| {
            Some(per(&|c: &[f64]| {
                c.get(((c.len().max(1) - 1) as f64 * q).round() as usize)
                    .copied()
                    .unwrap_or(0.0)
            }))
        };
        Self {
            min: per(&|c| c.first().copied().unwrap_or(0.0)),
            max: per(&|c| c.last().copied().unwrap_or(0.0)),
            mean: per(&mean),
            std: per(&|c| {
                let m = mean(c);
                (c.iter().map(|v| (v - m).powi(2)).sum::<f64>() / c.len().max(1) as f64).sqrt()
            }),
            count: vec![columns.first().map_or(0, |c| c.len() as u64)],
            q01: quantile(0.01),
            q10: quantile(0.10),
            q50: quantile(0.50),
            q90: quantile(0.90),
            q99: quantile(0.99),
        }
    }
}

/// Per-channel statistics of an image stream, stored with shape (C, 1, 1) as LeRobot does: RGB
/// in [0, 1], depth in metres (pixels without a return left out).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ImageStats {
    pub min: Vec<[[f64; 1]; 1]>,
    pub max: Vec<[[f64; 1]; 1]>,
    pub mean: Vec<[[f64; 1]; 1]>,
    pub std: Vec<[[f64; 1]; 1]>,
    pub count: Vec<u64>,
}

/// Running per-channel sums of an image stream.
#[derive(Debug, Clone)]
pub struct ImageStatsAccumulator {
    sum: Vec<f64>,
    sq: Vec<f64>,
    lo: Vec<f64>,
    hi: Vec<f64>,
    samples: Vec<u64>,
    images: u64,
}

impl ImageStatsAccumulator {
    pub fn new(channels: usize) -> Self {
        Self {
            sum: vec![0.0; channels],
            sq: vec![0.0; channels],
            lo: vec![f64::INFINITY; channels],
            hi: vec![f64::NEG_INFINITY; channels],
            samples: vec![0; channels],
            images: 0,
        }
    }

    fn push(&mut self, c: usize, v: f64) {
        self.sum[c] += v;
        self.sq[c] += v * v;
        self.lo[c] = self.lo[c].min(v);
        self.hi[c] = self.hi[c].max(v);
        self.samples[c] += 1;
    }

    /// An RGB image (3 channels), scaled to [0, 1].
    pub fn add(&mut self, image: &crate::Image) {
        self.images += 1;
        for p in image.rgb.chunks_exact(3) {
            for (c, &v) in p.iter().enumerate() {
                self.push(c, f64::from(v) / 255.0);
            }
        }
    }

    /// A depth map (1 channel), in metres.
    pub fn add_depth(&mut self, depth: &crate::DepthImage) {
        self.images += 1;
        for m in depth.metres().flatten() {
            self.push(0, m);
        }
    }

    pub fn finish(&self) -> ImageStats {
        let per = |f: &dyn Fn(usize) -> f64| (0..self.sum.len()).map(|c| [[f(c)]]).collect();
        let n = |c: usize| self.samples[c].max(1) as f64;
        let seen = |c: usize, v: f64| if self.samples[c] == 0 { 0.0 } else { v };
        ImageStats {
            min: per(&|c| seen(c, self.lo[c])),
            max: per(&|c| seen(c, self.hi[c])),
            mean: per(&|c| self.sum[c] / n(c)),
            std: per(&|c| ((self.sq[c] / n(c) - (self.sum[c] / n(c)).powi(2)).max(0.0)).sqrt()),
            count: vec![self.images],
        }
    }
}
