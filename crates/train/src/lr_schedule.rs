//! Cosine learning-rate schedule with linear warmup, as `diffusers.optimization.
//! get_cosine_schedule_with_warmup` (half a cosine cycle) drives a PyTorch `LambdaLR`:
//! the optimizer step with index s uses base_lr * lambda(s), so step 0 has lr 0.

use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CosineWithWarmup {
    pub base_lr: f64,
    pub warmup_steps: usize,
    pub total_steps: usize,
}

impl From<&sp_policy::TrainingConfig> for CosineWithWarmup {
    fn from(training: &sp_policy::TrainingConfig) -> Self {
        Self {
            base_lr: training.lr,
            warmup_steps: training.warmup_steps,
            total_steps: training.steps,
        }
    }
}

impl CosineWithWarmup {
    /// Learning rate of optimizer step `step` (0-based).
    pub fn lr(&self, step: usize) -> f64 {
        if step < self.warmup_steps {
            return self.base_lr * step as f64 / self.warmup_steps.max(1) as f64;
        }
        let span = self.total_steps.saturating_sub(self.warmup_steps).max(1) as f64;
        // Held at the end of the schedule past total_steps (diffusers would rise again).
        let progress = ((step - self.warmup_steps) as f64 / span).min(1.0);
        let factor = 0.5 * (1.0 + (std::f64::consts::PI * progress).cos());
        self.base_lr * factor.max(0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn warmup_then_cosine_to_zero() {
        let s = CosineWithWarmup {
            base_lr: 1e-4,
            warmup_steps: 500,
            total_steps: 1500,
        };
        assert_eq!(s.lr(0), 0.0);
        assert!((s.lr(250) - 5e-5).abs() < 1e-12);
        assert!((s.lr(500) - 1e-4).abs() < 1e-12);
        assert!((s.lr(1000) - 5e-5).abs() < 1e-12);
        assert!(s.lr(1500).abs() < 1e-12);
        assert_eq!(s.lr(2000), 0.0);
    }
}
