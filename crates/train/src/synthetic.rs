//! Synthetic reaching trajectories: a point moves from a random start to a random goal along a
//! minimum-jerk profile. Observation per step: [position (2), goal (2), phase in [0, 1]] (the
//! phase makes the expert a function of the observation); action: the next
//! position (absolute, as the benchmark's end-effector actions). Windows are cut as Diffusion
//! Policy's sampler cuts them: T steps starting To-1 before the current step, edge-replicated.

use burn::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sp_diffusion::UnetArchitecture;
use sp_policy::encoder::EncoderVariant;
use sp_policy::{DataShape, ObsBatch, PolicyConfig, TrainingConfig};

use crate::BatchSource;

pub const OBS_DIM: usize = 5;
pub const ACTION_DIM: usize = 2;

/// A state-only policy for these trajectories (Ds = [`OBS_DIM`], Da = [`ACTION_DIM`]) with
/// the UNet level widths `down_dims`, trained by `training`: otherwise the paper preset
/// (Diffusion Policy's DDPM-100 with epsilon prediction).
pub fn policy_config(down_dims: Vec<usize>, training: TrainingConfig) -> PolicyConfig {
    PolicyConfig {
        unet: UnetArchitecture::with_down_dims(down_dims),
        training,
        ..PolicyConfig::paper(
            EncoderVariant::StateOnly,
            DataShape::state_only(OBS_DIM, ACTION_DIM),
        )
    }
}

/// Training windows of (obs (To, Do), actions (T, Da)), row-major.
#[derive(Debug, Clone)]
pub struct SyntheticTrajectories {
    pub obs_steps: usize,
    pub horizon: usize,
    obs: Vec<f32>,
    actions: Vec<f32>,
}

fn min_jerk(tau: f32) -> f32 {
    tau * tau * tau * (10.0 - 15.0 * tau + 6.0 * tau * tau)
}

impl SyntheticTrajectories {
    /// `episodes` trajectories of `episode_len` steps, one window per step.
    pub fn generate(
        episodes: usize,
        episode_len: usize,
        obs_steps: usize,
        horizon: usize,
        seed: u64,
    ) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (mut obs, mut actions) = (Vec::new(), Vec::new());
        let last = episode_len.saturating_sub(1) as isize;
        for _ in 0..episodes {
            let start: [f32; 2] = [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)];
            let goal: [f32; 2] = [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)];
            let position = |k: isize| {
                let tau = k.clamp(0, last) as f32 / last.max(1) as f32;
                let s = min_jerk(tau);
                [
                    start[0] + (goal[0] - start[0]) * s,
                    start[1] + (goal[1] - start[1]) * s,
                ]
            };
            for k in 0..episode_len as isize {
                let first = k - (obs_steps as isize - 1);
                for j in first..=k {
                    obs.extend(position(j));
                    obs.extend(goal);
                    obs.push(j.clamp(0, last) as f32 / last.max(1) as f32);
                }
                for j in first..first + horizon as isize {
                    // action at step j: the position of step j + 1 (edge-replicated)
                    actions.extend(position(j.max(0) + 1));
                }
            }
        }
        Self {
            obs_steps,
            horizon,
            obs,
            actions,
        }
    }

    /// Every observation frame, (N * To) rows of Do.
    pub fn obs_rows(&self) -> &[f32] {
        &self.obs
    }

    /// Every action, (N * T) rows of Da.
    pub fn action_rows(&self) -> &[f32] {
        &self.actions
    }
}

impl BatchSource for SyntheticTrajectories {
    fn len(&self) -> usize {
        self.obs.len() / (self.obs_steps * OBS_DIM)
    }

    /// The windows at `indices`: state (B, To, Do), actions (B, T, Da).
    fn batch(&self, indices: &[usize], device: &Device) -> (ObsBatch, Tensor<3>) {
        let (o, a) = (self.obs_steps * OBS_DIM, self.horizon * ACTION_DIM);
        let obs: Vec<f32> = indices
            .iter()
            .flat_map(|&i| &self.obs[i * o..(i + 1) * o])
            .copied()
            .collect();
        let act: Vec<f32> = indices
            .iter()
            .flat_map(|&i| &self.actions[i * a..(i + 1) * a])
            .copied()
            .collect();
        let b = indices.len();
        (
            ObsBatch::state_only(Tensor::from_data(
                TensorData::new(obs, [b, self.obs_steps, OBS_DIM]),
                device,
            )),
            Tensor::from_data(TensorData::new(act, [b, self.horizon, ACTION_DIM]), device),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::BatchSource;

    #[test]
    fn windows_are_edge_replicated_and_consistent() {
        let data = SyntheticTrajectories::generate(1, 10, 2, 16, 0);
        assert_eq!(data.len(), 10);
        let obs = data.obs_rows();
        let frame = |window: usize, t: usize| {
            let i = (window * 2 + t) * OBS_DIM;
            &obs[i..i + OBS_DIM]
        };
        // Window 0: both obs frames are step 0 (padding before).
        assert_eq!(frame(0, 0), frame(0, 1));
        // Window 1's first frame is step 0, its last frame is step 1.
        assert_eq!(frame(1, 0), frame(0, 0));
        assert!((frame(1, 1)[4] - 1.0 / 9.0).abs() < 1e-6);
        // The action at step 0 is the position at step 1 (obs frame 1 of window 1).
        let actions = data.action_rows();
        let w1 = 16 * ACTION_DIM;
        assert_eq!(actions[w1..w1 + 2], frame(1, 1)[0..2]);
        // Past the end, actions repeat the final position (padding after).
        assert_eq!(actions[w1 - 2..w1], actions[w1 - 4..w1 - 2]);
    }
}
