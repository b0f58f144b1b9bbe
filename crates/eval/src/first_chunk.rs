//! Where a policy aims before any feedback: the gripper position at the end (step T-1) of the
//! chunk it samples from each held-out episode's first observation, measured by the task itself
//! ([`sp_sim::tasks::Task::aim_metrics`]); the evaluator knows no task.

use std::collections::BTreeMap;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use sp_policy::{DiffusionPolicy, ObsHistory};
use sp_sim::{Env, EnvConfig};

use crate::{EVAL_SEED_BASE, EvalError, step_inputs};

/// One seed's aim, as its task measures it.
#[derive(Debug, Clone, serde::Serialize)]
pub struct FirstChunkAim {
    pub seed: u64,
    pub metrics: BTreeMap<&'static str, f64>,
}

/// The first chunk's aim on `episodes` held-out seeds (EVAL_SEED_BASE + offset ..); empty when
/// the task measures no aim.
pub fn first_chunk_aims(
    policy: &DiffusionPolicy,
    env_config: &EnvConfig,
    episodes: usize,
    seed_offset: u64,
) -> Result<Vec<FirstChunkAim>, EvalError> {
    if env_config.task.build().aim_metrics_doc().is_none() {
        return Ok(Vec::new());
    }
    let image_size = policy.config().encoder.images().map_or([0, 0], |i| i.image_size);
    let mut rng = ChaCha8Rng::seed_from_u64(seed_offset);
    let mut env: Option<Env> = None;
    let mut aims = Vec::with_capacity(episodes);
    for i in 0..episodes {
        let seed = EVAL_SEED_BASE + seed_offset + i as u64;
        let mut e = Env::next(env.take(), env_config, seed)?;
        let mut history = ObsHistory::new(policy.config().obs_steps);
        history.push(step_inputs(&e.observe()?));
        // (1, T, Da) -> the last row's position (the pose layout starts with x, y, z)
        let chunk = policy.sample(&history.batch(image_size, &policy.device()), &mut rng)?;
        let [_, t, da] = chunk.dims();
        let last = chunk
            .slice([0..1, t - 1..t, 0..3.min(da)])
            .into_data()
            .try_to_vec::<f32>()
            .map_err(|e| EvalError::Unsupported(format!("sampled actions are not f32: {e:?}")))?;
        let aim = [last[0], last[1], last[2]].map(f64::from);
        aims.push(FirstChunkAim {
            seed,
            metrics: e.aim_metrics(aim),
        });
        env = Some(e);
    }
    Ok(aims)
}

/// The median of |value| of each metric over `aims`.
pub fn median_abs(aims: &[FirstChunkAim]) -> BTreeMap<&'static str, f64> {
    let names = aims
        .first()
        .map(|a| a.metrics.keys().copied().collect::<Vec<_>>());
    names
        .unwrap_or_default()
        .into_iter()
        .map(|name| {
            let mut v: Vec<f64> = aims
                .iter()
                .filter_map(|a| a.metrics.get(name))
                .map(|x| x.abs())
                .collect();
            v.sort_by(f64::total_cmp);
            (name, v.get(v.len() / 2).copied().unwrap_or(f64::NAN))
        })
        .collect()
}
