//! The resumable state of a run, `<dir>/state/`: the trained weights (`policy/`), their EMA
//! (`ema/`), the optimizer moments (`optimizer.bpk`) and `state.json` (step, RNG position, EMA
//! step, losses so far, the recipe and the parameter ids), replaced atomically at each
//! checkpoint.

use std::path::Path;

use burn::module::{Module, ModuleMapper, ModuleVisitor, Param, ParamId};
use burn::prelude::*;
use serde::{Deserialize, Serialize};
use sp_diffusion::EmaModel;
use sp_policy::TrainingConfig;

use super::{FitConfig, Run};
use crate::TrainError;

const STATE_DIR: &str = "state";
const STATE_FILE: &str = "state.json";
const OPTIMIZER_FILE: &str = "optimizer.bpk";

/// What `state.json` records besides the weights.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub(super) struct RunState {
    /// Steps done.
    step: usize,
    /// Position of the run's RNG stream (ChaCha8 word position), as a decimal string.
    rng_word_pos: String,
    ema_step: usize,
    losses: Vec<f32>,
    training: TrainingConfig,
    run: FitConfig,
    /// The policy's parameter ids in visiting order: the optimizer state is keyed by them, so a
    /// resumed policy takes them over.
    param_ids: Vec<u64>,
}

impl RunState {
    /// Writes `run` to `<dir>/state`, replacing the previous state atomically.
    pub(super) fn save(
        run: &Run,
        dir: &Path,
        training: &TrainingConfig,
        config: &FitConfig,
    ) -> Result<(), TrainError> {
        let state = Self {
            step: run.step,
            rng_word_pos: run.rng.get_word_pos().to_string(),
            ema_step: run.ema.optimization_step(),
            losses: run.losses.clone(),
            training: training.clone(),
            run: config.clone(),
            param_ids: param_ids(&run.policy),
        };
        sp_io::write_dir_atomically(&dir.join(STATE_DIR), |tmp| {
            run.policy.valid().save(&tmp.join("policy"))?;
            run.ema.model().save(&tmp.join("ema"))?;
            let optimizer_path = tmp.join(OPTIMIZER_FILE);
            run.optimizer
                .save(&optimizer_path)
                .map_err(|source| TrainError::Optimizer {
                    path: optimizer_path,
                    source,
                })?;
            let state_path = tmp.join(STATE_FILE);
            let json = serde_json::to_string(&state).map_err(|e| TrainError::state(&state_path, e))?;
            std::fs::write(&state_path, json).map_err(|e| TrainError::state(&state_path, e))
        })
    }

    /// `fresh` continued from `<dir>/state` when it exists (unchanged otherwise). The state must
    /// come from a run of the same recipe, seed and workers.
    pub(super) fn resume(
        mut fresh: Run,
        dir: &Path,
        training: &TrainingConfig,
        config: &FitConfig,
    ) -> Result<Run, TrainError> {
        let dir = dir.join(STATE_DIR);
        if let Some(aside) = sp_io::recover_dir(&dir)? {
            eprintln!(
                "resume: {} was left aside by an interrupted checkpoint; continuing from it",
                aside.display()
            );
        }
        if !dir.exists() {
            eprintln!("resume: no saved state in {}; starting at step 0", dir.display());
            return Ok(fresh);
        }
        let state_path = dir.join(STATE_FILE);
        let text = std::fs::read_to_string(&state_path).map_err(|e| TrainError::state(&state_path, e))?;
        let state: Self = serde_json::from_str(&text).map_err(|e| TrainError::state(&state_path, e))?;
        let differing = differing_settings(&state, training, config);
        if !differing.is_empty() {
            return Err(TrainError::state(
                &state_path,
                format!("was written by a run with other {}", differing.join(", ")),
            ));
        }
        let loaded = fresh.policy.load_weights(&dir.join("policy"))?;
        if param_ids(&loaded).len() != state.param_ids.len() {
            return Err(TrainError::state(
                &state_path,
                "lists another number of parameters than the policy has",
            ));
        }
        let policy = with_param_ids(loaded, &state.param_ids);
        let ema_model = policy.valid().load_weights(&dir.join("ema"))?;
        let optimizer_path = dir.join(OPTIMIZER_FILE);
        fresh.optimizer = fresh
            .optimizer
            .load(&optimizer_path)
            .map_err(|source| TrainError::Optimizer {
                path: optimizer_path,
                source,
            })?;
        fresh.rng.set_word_pos(
            state
                .rng_word_pos
                .parse::<u128>()
                .map_err(|e| TrainError::state(&state_path, e))?,
        );
        fresh.ema = EmaModel::from_parts(ema_model, training.ema, state.ema_step);
        fresh.policy = policy;
        fresh.step = state.step;
        fresh.losses = state.losses;
        eprintln!("resume: continuing from step {} of {}", fresh.step, dir.display());
        Ok(fresh)
    }
}

/// The settings (`training.<field>`, `seed`, `workers`) of `state` that differ from this run's.
fn differing_settings(state: &RunState, training: &TrainingConfig, config: &FitConfig) -> Vec<String> {
    let as_map = |t: &TrainingConfig| match serde_json::to_value(t) {
        Ok(serde_json::Value::Object(map)) => map,
        _ => serde_json::Map::new(),
    };
    let (saved, now) = (as_map(&state.training), as_map(training));
    let mut differing: Vec<String> = now
        .iter()
        .filter(|(k, v)| saved.get(*k) != Some(*v))
        .map(|(k, v)| {
            let before = saved.get(k).unwrap_or(&serde_json::Value::Null);
            format!("training.{k} (saved {before}, now {v})")
        })
        .collect();
    if state.run.seed != config.seed {
        differing.push(format!("seed (saved {}, now {})", state.run.seed, config.seed));
    }
    if state.run.workers != config.workers {
        differing.push(format!(
            "workers (saved {}, now {})",
            state.run.workers, config.workers
        ));
    }
    differing
}

/// Parameter ids of a module in visiting order.
fn param_ids<M: Module>(module: &M) -> Vec<u64> {
    struct Ids(Vec<u64>);
    impl ModuleVisitor for Ids {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            self.0.push(param.id.val());
        }
    }
    let mut ids = Ids(Vec::new());
    module.visit(&mut ids);
    ids.0
}

/// The module with its parameters' ids replaced, in visiting order.
fn with_param_ids<M: Module>(module: M, ids: &[u64]) -> M {
    struct SetIds<'a>(std::slice::Iter<'a, u64>);
    impl ModuleMapper for SetIds<'_> {
        fn map_float<const D: usize>(&mut self, mut param: Param<Tensor<D>>) -> Param<Tensor<D>> {
            if let Some(&id) = self.0.next() {
                param.id = ParamId::from(id);
            }
            param
        }
    }
    module.map(&mut SetIds(ids.iter()))
}
