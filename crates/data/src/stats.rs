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

/// Per-channel statistics of images in [0, 1] (LeRobot stores them with shape (3, 1, 1)).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ImageStats {
    pub min: [[[f64; 1]; 1]; 3],
    pub max: [[[f64; 1]; 1]; 3],
    pub mean: [[[f64; 1]; 1]; 3],
    pub std: [[[f64; 1]; 1]; 3],
    pub count: Vec<u64>,
}

/// Running per-channel sums of images.
#[derive(Debug, Clone)]
pub struct ImageStatsAccumulator {
    sum: [f64; 3],
    sq: [f64; 3],
    lo: [u8; 3],
    hi: [u8; 3],
    pixels: u64,
    images: u64,
}

impl Default for ImageStatsAccumulator {
    fn default() -> Self {
        Self {
            sum: [0.0; 3],
            sq: [0.0; 3],
            lo: [255; 3],
            hi: [0; 3],
            pixels: 0,
            images: 0,
        }
    }
}

impl ImageStatsAccumulator {
    pub fn add(&mut self, image: &crate::Image) {
        self.images += 1;
        for p in image.rgb.chunks_exact(3) {
            for c in 0..3 {
                let v = f64::from(p[c]);
                self.sum[c] += v;
                self.sq[c] += v * v;
                self.lo[c] = self.lo[c].min(p[c]);
                self.hi[c] = self.hi[c].max(p[c]);
            }
            self.pixels += 1;
        }
    }

    pub fn finish(&self) -> ImageStats {
        let n = self.pixels.max(1) as f64;
        let wrap = |f: &dyn Fn(usize) -> f64| [[[f(0)]], [[f(1)]], [[f(2)]]];
        ImageStats {
            min: wrap(&|c| f64::from(self.lo[c]) / 255.0),
            max: wrap(&|c| f64::from(self.hi[c]) / 255.0),
            mean: wrap(&|c| self.sum[c] / n / 255.0),
            std: wrap(&|c| ((self.sq[c] / n - (self.sum[c] / n).powi(2)).max(0.0)).sqrt() / 255.0),
            count: vec![self.images],
        }
    }
}
