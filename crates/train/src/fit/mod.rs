//! The training loop: AdamW, cosine learning rate with warmup and an EMA of the weights, all set
//! by the policy's own [`TrainingConfig`]; this process's seed, workers and step budget by
//! [`FitConfig`].

mod progress;
mod state;

use std::time::Instant;

use burn::optim::{AdamWConfig, GradientsParams, ModuleOptimizer};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use sp_diffusion::EmaModel;
use sp_policy::{DiffusionPolicy, TrainingConfig};

use crate::data_parallel::sharded_gradients;
use crate::{BatchSource, CosineWithWarmup, TrainError};
use progress::Progress;
use state::RunState;

/// How this process runs the policy's training recipe. The random streams depend on every
/// field but `stop_at`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FitConfig {
    pub seed: u64,
    /// Threads that share each step's batch (`data_parallel`). 1 runs the step on this thread;
    /// more give each shard its own random stream.
    pub workers: usize,
    /// Stop after this many steps of the schedule (a step budget for this process; a resumed
    /// run continues later). None: run to the recipe's `steps`.
    #[serde(default)]
    pub stop_at: Option<usize>,
}

impl Default for FitConfig {
    fn default() -> Self {
        Self {
            seed: 0,
            workers: 1,
            stop_at: None,
        }
    }
}

/// Where a run keeps its resumable state, and how often it is written.
#[derive(Debug, Clone, PartialEq)]
pub struct Checkpointing {
    /// Holds `state/` (trained weights, EMA weights, optimizer state, step and RNG position),
    /// replaced atomically at each checkpoint.
    pub dir: std::path::PathBuf,
    /// Steps between checkpoints (and one at the end).
    pub every: usize,
    /// Continue from `dir/state` if it exists.
    pub resume: bool,
}

/// The error a periodic hook returns.
pub type HookError = Box<dyn std::error::Error + Send + Sync>;

/// What `Periodic` runs: steps done, the EMA policy.
pub type PeriodicRun<'a> = Box<dyn FnMut(usize, &DiffusionPolicy) -> Result<(), HookError> + 'a>;

/// Something run on the EMA policy (on the plain device) every `every` steps, such as a
/// closed-loop evaluation on the benchmark; it gets the number of steps done.
pub struct Periodic<'a> {
    pub every: usize,
    pub run: PeriodicRun<'a>,
}

/// What a run does besides training; all optional (`FitHooks::default()`: none).
#[derive(Default)]
pub struct FitHooks<'a> {
    /// A bar that shows loss, rate and ETA.
    pub progress: Option<&'a indicatif::ProgressBar>,
    /// Resumable checkpoints of the whole training state.
    pub checkpoints: Option<&'a Checkpointing>,
    pub periodic: Option<Periodic<'a>>,
}

/// What a run measured.
#[derive(Debug, Clone, Serialize)]
pub struct FitReport {
    /// Loss of every step (those before a resume included).
    pub losses: Vec<f32>,
    /// Step this process started from (0 unless resumed).
    pub resumed_from: usize,
    pub wall_secs: f64,
    pub samples_per_sec: f64,
}

/// Everything a step changes: what a checkpoint saves and a resume restores.
struct Run {
    policy: DiffusionPolicy,
    ema: EmaModel<DiffusionPolicy>,
    optimizer: ModuleOptimizer,
    rng: ChaCha8Rng,
    /// Steps done.
    step: usize,
    losses: Vec<f32>,
}

impl Run {
    fn fresh(policy: DiffusionPolicy, training: &TrainingConfig, config: &FitConfig) -> Self {
        // burn draws a parameter's initial values from the seeded device when the parameter is
        // first read, so the order of first reads decides the initial weights. It is fixed
        // here: the UNet's final convolution first, then every other parameter in visiting
        // order (the EMA's copy), the order runs have always used, so seeded runs reproduce.
        let _ = policy.device();
        let optimizer = AdamWConfig::new()
            .with_beta_1(training.betas[0] as f32)
            .with_beta_2(training.betas[1] as f32)
            .with_epsilon(training.epsilon as f32)
            .with_weight_decay(training.weight_decay as f32)
            .init();
        Self {
            ema: EmaModel::new(&policy, training.ema),
            policy,
            optimizer,
            rng: ChaCha8Rng::seed_from_u64(config.seed),
            step: 0,
            losses: Vec::with_capacity(training.steps),
        }
    }
}

/// Mean loss of one batch and its gradient, on `workers` threads or on this one.
fn batch_gradients(
    run: &mut Run,
    data: &dyn BatchSource,
    batch_size: usize,
    workers: usize,
) -> Result<(f32, GradientsParams), TrainError> {
    if workers > 1 {
        let indices = data.sample_indices(batch_size, &mut run.rng);
        return Ok(sharded_gradients(
            &run.policy,
            data,
            &indices,
            workers,
            &mut run.rng,
        )?);
    }
    // On this thread, from the run's own stream (not a shard seed drawn from it): one worker
    // keeps the random stream, and the resumable states, of runs before workers existed.
    let device = run.policy.device();
    let (obs, actions) = data.sample_batch(batch_size, &mut run.rng, &device);
    let loss = run.policy.loss(&obs, actions, &mut run.rng)?;
    let value = loss.clone().into_scalar::<f32>();
    Ok((value, GradientsParams::from_grads(loss.backward(), &run.policy)))
}

/// Trains `policy` (built on an autodiff device) on `data` with its config's training recipe;
/// returns the trained weights, their EMA (on the plain device) and the loss curve. With
/// `hooks.checkpoints`, the whole training state is written every `every` steps and a resumed
/// run continues exactly (same step, learning rate, RNG stream, optimizer moments and EMA).
pub fn fit(
    policy: DiffusionPolicy,
    data: &dyn BatchSource,
    config: &FitConfig,
    hooks: FitHooks<'_>,
) -> Result<(DiffusionPolicy, EmaModel<DiffusionPolicy>, FitReport), TrainError> {
    if data.is_empty() {
        return Err(TrainError::EmptyData);
    }
    let FitHooks {
        progress,
        checkpoints,
        mut periodic,
    } = hooks;
    let training = policy.config().training.clone();
    let mut run = Run::fresh(policy, &training, config);
    if let Some(c) = checkpoints.filter(|c| c.resume) {
        run = RunState::resume(run, &c.dir, &training, config)?;
    }
    let schedule = CosineWithWarmup::from(&training);
    let first_step = run.step;
    let progress = Progress::new(progress, training.steps, first_step);
    let start = Instant::now();
    let last = config.stop_at.unwrap_or(training.steps).min(training.steps);
    for step in first_step..last {
        let (value, grads) = batch_gradients(&mut run, data, training.batch_size, config.workers)?;
        if !value.is_finite() {
            return Err(TrainError::NonFiniteLoss { step, value });
        }
        run.policy = run.optimizer.step(schedule.lr(step), run.policy, grads);
        run.ema.update(&run.policy);
        run.losses.push(value);
        run.step = step + 1;
        progress.step_done(run.step, value, start);
        if let Some(c) = checkpoints
            && (run.step.is_multiple_of(c.every.max(1)) || run.step == training.steps)
        {
            RunState::save(&run, &c.dir, &training, config)?;
        }
        if let Some(p) = periodic.as_mut()
            && run.step.is_multiple_of(p.every.max(1))
        {
            (p.run)(run.step, run.ema.model()).map_err(|source| TrainError::Hook {
                step: run.step,
                source,
            })?;
        }
    }
    let wall_secs = start.elapsed().as_secs_f64();
    let report = FitReport {
        samples_per_sec: ((last.max(first_step) - first_step) * training.batch_size) as f64
            / wall_secs.max(1e-9),
        losses: run.losses,
        resumed_from: first_step,
        wall_secs,
    };
    Ok((run.policy, run.ema, report))
}
