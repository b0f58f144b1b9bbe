//! Where a `reach` policy aims before any feedback: the last action (step T-1) of the chunk it
//! samples from the first observation, against the target, split along the left camera's
//! optical axis (depth) and across it (lateral), in target radii. A policy that reads depth has
//! small depth errors; a depth-blind one spreads them over the task's depth interval (+-4 radii
//! at the default rig: a median near 2) while its lateral errors stay small.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use sp_policy::{DiffusionPolicy, ObsHistory};
use sp_sim::rig::{dot, sub};
use sp_sim::tasks::{body_position, geom_radius};
use sp_sim::{Env, EnvConfig, TaskKind};

use crate::{EVAL_SEED_BASE, EvalError, step_inputs};

/// One seed's aim error, in radii of its target.
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct AimError {
    pub seed: u64,
    /// Along the left camera's optical axis; positive: beyond the target.
    pub depth: f64,
    /// Across the optical axis.
    pub lateral: f64,
}

impl AimError {
    /// The aim point inside the target.
    pub fn inside(&self) -> bool {
        self.depth.hypot(self.lateral) < 1.0
    }
}

/// Aim errors of `policy` on `episodes` held-out seeds of `reach` (EVAL_SEED_BASE + offset ..).
pub fn reach_aim_errors(
    policy: &DiffusionPolicy,
    env_config: &EnvConfig,
    episodes: usize,
    seed_offset: u64,
) -> Result<Vec<AimError>, EvalError> {
    if env_config.task != TaskKind::Reach {
        return Err(EvalError::Unsupported(format!(
            "aim errors need a target to aim at: task `reach`, not `{}`",
            env_config.task.name()
        )));
    }
    let image_size = policy.config().encoder.images().map_or([0, 0], |i| i.image_size);
    let mut rng = ChaCha8Rng::seed_from_u64(seed_offset);
    let mut env: Option<Env> = None;
    let mut errors = Vec::with_capacity(episodes);
    for i in 0..episodes {
        let seed = EVAL_SEED_BASE + seed_offset + i as u64;
        let mut e = Env::next(env.take(), env_config, seed)?;
        let mut history = ObsHistory::new(policy.config().obs_steps);
        history.push(step_inputs(&e.observe()?));
        // (1, T, Da) -> the last row's position
        let chunk = policy.sample(&history.batch(image_size, &policy.device()), &mut rng)?;
        let [_, t, da] = chunk.dims();
        let last = chunk
            .slice([0..1, t - 1..t, 0..3.min(da)])
            .into_data()
            .try_to_vec::<f32>()
            .map_err(|e| EvalError::Unsupported(format!("sampled actions are not f32: {e:?}")))?;
        let target = body_position(e.data_mut(), "target");
        let radius = geom_radius(e.data_mut(), "target");
        let camera = e.rig().left;
        let d = sub([last[0] as f64, last[1] as f64, last[2] as f64], target);
        let along = dot(d, camera.forward());
        errors.push(AimError {
            seed,
            depth: along / radius,
            lateral: (dot(d, d) - along * along).max(0.0).sqrt() / radius,
        });
        env = Some(e);
    }
    Ok(errors)
}

/// Median of |values|.
pub fn median_abs(values: impl Iterator<Item = f64>) -> f64 {
    let mut v: Vec<f64> = values.map(f64::abs).collect();
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
}
