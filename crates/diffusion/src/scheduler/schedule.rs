//! The training noise schedule: betas and cumulative alphas, computed as diffusers does
//! (betas in f64, stored as f32, cumulative product in f32).

use burn::prelude::*;
use serde::{Deserialize, Serialize};

/// How betas are spaced over the training timesteps.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BetaSchedule {
    /// Nichol & Dhariwal's cosine schedule, betas capped at 0.999 (`squaredcos_cap_v2`).
    SquaredcosCapV2,
    /// Betas evenly spaced from `beta_start` to `beta_end`.
    Linear { beta_start: f32, beta_end: f32 },
}

/// betas, alphas = 1 - betas, alphas_cumprod, each of length N_train.
#[derive(Debug, Clone, PartialEq)]
pub struct NoiseSchedule {
    pub betas: Vec<f32>,
    pub alphas_cumprod: Vec<f32>,
}

impl NoiseSchedule {
    pub fn new(schedule: BetaSchedule, num_train_timesteps: usize) -> Self {
        let n = num_train_timesteps;
        let betas: Vec<f32> = match schedule {
            BetaSchedule::SquaredcosCapV2 => {
                let alpha_bar = |t: f64| ((t + 0.008) / 1.008 * std::f64::consts::FRAC_PI_2).cos().powi(2);
                (0..n)
                    .map(|i| {
                        let (t1, t2) = (i as f64 / n as f64, (i + 1) as f64 / n as f64);
                        (1.0 - alpha_bar(t2) / alpha_bar(t1)).min(0.999) as f32
                    })
                    .collect()
            }
            BetaSchedule::Linear { beta_start, beta_end } => (0..n)
                .map(|i| {
                    let frac = i as f64 / (n - 1) as f64;
                    (beta_start as f64 + frac * (beta_end as f64 - beta_start as f64)) as f32
                })
                .collect(),
        };
        let alphas_cumprod = betas
            .iter()
            .scan(1f32, |acc, &beta| {
                *acc *= 1.0 - beta;
                Some(*acc)
            })
            .collect();
        Self {
            betas,
            alphas_cumprod,
        }
    }

    pub fn num_train_timesteps(&self) -> usize {
        self.betas.len()
    }

    /// x_t = sqrt(abar_t) x0 + sqrt(1 - abar_t) noise. x0, noise (B, T, Da); timesteps (B).
    pub fn add_noise(&self, x0: Tensor<3>, noise: Tensor<3>, timesteps: &[usize]) -> Tensor<3> {
        let device = x0.device();
        let b = timesteps.len();
        let coefficient = |f: fn(f32) -> f32| {
            let values: Vec<f32> = timesteps.iter().map(|&t| f(self.alphas_cumprod[t])).collect();
            // (B) -> (B, 1, 1)
            Tensor::<1>::from_floats(values.as_slice(), &device).reshape([b, 1, 1])
        };
        let signal = coefficient(|a| a.sqrt());
        let noise_scale = coefficient(|a| (1.0 - a).sqrt());
        x0 * signal + noise * noise_scale
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The values DESIGN.md 4.3 quotes from diffusers.
    #[test]
    fn squaredcos_matches_quoted_values() {
        let s = NoiseSchedule::new(BetaSchedule::SquaredcosCapV2, 100);
        let close = |a: f32, b: f32| (a - b).abs() <= 1e-4 * b.abs();
        assert!(close(s.betas[0], 6.3128e-4), "{}", s.betas[0]);
        assert!(close(s.betas[50], 3.1546e-2), "{}", s.betas[50]);
        assert!(close(s.betas[98], 0.74994), "{}", s.betas[98]);
        assert_eq!(s.betas[99], 0.999);
        assert!(close(s.alphas_cumprod[49], 0.493844), "{}", s.alphas_cumprod[49]);
    }
}
