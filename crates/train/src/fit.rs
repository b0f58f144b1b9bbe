//! The training loop: AdamW with the Diffusion Policy settings, cosine LR with warmup, EMA.

use std::time::Instant;

use burn::module::{Module, ModuleMapper, ModuleVisitor, Param, ParamId};
use burn::optim::{AdamWConfig, GradientsParams};
use burn::prelude::*;
use indicatif::{ProgressBar, ProgressStyle};
use rand::RngCore;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use sp_diffusion::{EmaConfig, EmaModel};
use sp_policy::{DiffusionPolicy, ObsBatch, PolicyError};

use crate::CosineWithWarmup;
use crate::data_parallel::sharded_gradients;

/// Where training batches come from: any dataset, sampled with the trainer's RNG. Shared by the
/// data-parallel workers, so `Sync`.
pub trait BatchSource: Sync {
    /// Number of training windows.
    fn len(&self) -> usize;

    fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The windows at `indices`: observations and action chunks (B, T, Da) in data units.
    fn batch(&self, indices: &[usize], device: &Device) -> (ObsBatch, Tensor<3>);

    /// `size` window indices drawn uniformly with replacement.
    fn sample_indices(&self, size: usize, rng: &mut dyn RngCore) -> Vec<usize> {
        (0..size).map(|_| rng.random_range(0..self.len())).collect()
    }

    /// A batch of `size` windows drawn uniformly with replacement.
    fn sample_batch(&self, size: usize, rng: &mut dyn RngCore, device: &Device) -> (ObsBatch, Tensor<3>) {
        let indices = self.sample_indices(size, rng);
        self.batch(&indices, device)
    }
}

/// Optimiser and loop settings; defaults are Diffusion Policy's (DESIGN.md 4.3).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FitConfig {
    pub steps: usize,
    pub batch_size: usize,
    pub lr: f64,
    pub warmup_steps: usize,
    pub betas: (f32, f32),
    pub weight_decay: f32,
    pub epsilon: f32,
    pub ema: EmaConfig,
    pub seed: u64,
    /// Noise draws per observation in each step's loss (see `DiffusionPolicy::loss`).
    #[serde(default = "one")]
    pub noise_samples: usize,
    /// Threads that share each step's batch (`data_parallel`). 1 runs the step on this thread;
    /// more give each shard its own random stream, so the run depends on this number.
    #[serde(default = "one")]
    pub workers: usize,
    /// Stop after this many steps of the schedule (a step budget for this process; `resume`
    /// continues later). None: run to `steps`.
    #[serde(default)]
    pub stop_at: Option<usize>,
}

fn one() -> usize {
    1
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

/// What `Periodic` runs: steps done, the EMA policy.
pub type PeriodicRun<'a> = Box<dyn FnMut(usize, &DiffusionPolicy) -> Result<(), PolicyError> + 'a>;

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
    pub progress: Option<&'a ProgressBar>,
    /// Resumable checkpoints of the whole training state.
    pub checkpoints: Option<&'a Checkpointing>,
    pub periodic: Option<Periodic<'a>>,
}

/// What `state/state.json` records besides the weights.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct RunState {
    /// Steps done.
    step: usize,
    /// Position of the run's RNG stream (ChaCha8 word position), as a decimal string.
    rng_word_pos: String,
    ema_step: usize,
    losses: Vec<f32>,
    config: FitConfig,
    /// The policy's parameter ids in visiting order: the optimizer state is keyed by them, so a
    /// resumed policy takes them over.
    param_ids: Vec<u64>,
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

impl Default for FitConfig {
    fn default() -> Self {
        Self {
            steps: 1000,
            batch_size: 64,
            lr: 1e-4,
            warmup_steps: 500,
            betas: (0.95, 0.999),
            weight_decay: 1e-6,
            epsilon: 1e-8,
            ema: EmaConfig::default(),
            seed: 0,
            noise_samples: 1,
            workers: 1,
            stop_at: None,
        }
    }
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

fn state_error(path: &std::path::Path, e: impl std::fmt::Display) -> PolicyError {
    PolicyError::Checkpoint {
        path: path.to_path_buf(),
        reason: e.to_string(),
    }
}

/// Trains `policy` (built on an autodiff device) on `data`; returns the trained weights, their
/// EMA (on the plain device) and the loss curve. With `hooks.checkpoints`, the whole training
/// state is written every `every` steps and a resumed run continues exactly (same step, learning
/// rate, RNG stream, optimizer moments and EMA).
pub fn fit(
    mut policy: DiffusionPolicy,
    data: &dyn BatchSource,
    config: &FitConfig,
    hooks: FitHooks<'_>,
) -> Result<(DiffusionPolicy, EmaModel<DiffusionPolicy>, FitReport), PolicyError> {
    if data.is_empty() {
        return Err(PolicyError::Data {
            field: "dataset".into(),
            reason: "has no training windows".into(),
        });
    }
    let FitHooks {
        progress,
        checkpoints,
        mut periodic,
    } = hooks;
    let device = policy.unet.final_conv.weight.val().device();
    let mut optimizer = AdamWConfig::new()
        .with_beta_1(config.betas.0)
        .with_beta_2(config.betas.1)
        .with_epsilon(config.epsilon)
        .with_weight_decay(config.weight_decay)
        .init();
    let schedule = CosineWithWarmup {
        base_lr: config.lr,
        warmup_steps: config.warmup_steps,
        total_steps: config.steps,
    };
    let mut ema = EmaModel::new(&policy, config.ema);
    let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
    let mut losses = Vec::with_capacity(config.steps);
    let mut first_step = 0;
    if let Some(c) = checkpoints.filter(|c| c.resume && c.dir.join("state").exists()) {
        let dir = c.dir.join("state");
        let state_path = dir.join("state.json");
        let text = std::fs::read_to_string(&state_path).map_err(|e| state_error(&state_path, e))?;
        let state: RunState = serde_json::from_str(&text).map_err(|e| state_error(&state_path, e))?;
        if state.config.steps != config.steps
            || state.config.batch_size != config.batch_size
            || state.config.seed != config.seed
            || state.config.lr != config.lr
            || state.config.workers != config.workers
        {
            return Err(state_error(
                &state_path,
                "was written by a run with other steps, batch size, seed, learning rate or workers",
            ));
        }
        let loaded = policy.load_weights(&dir.join("policy"))?;
        if param_ids(&loaded).len() != state.param_ids.len() {
            return Err(state_error(
                &state_path,
                "lists another number of parameters than the policy has",
            ));
        }
        policy = with_param_ids(loaded, &state.param_ids);
        let ema_model = policy.valid().load_weights(&dir.join("ema"))?;
        ema = EmaModel::from_parts(ema_model, config.ema, state.ema_step);
        let optimizer_path = dir.join("optimizer.bpk");
        optimizer = optimizer
            .load(&optimizer_path)
            .map_err(|e| state_error(&optimizer_path, e))?;
        rng.set_word_pos(
            state
                .rng_word_pos
                .parse::<u128>()
                .map_err(|e| state_error(&state_path, e))?,
        );
        first_step = state.step;
        losses = state.losses;
    }
    let save = |policy: &DiffusionPolicy,
                ema: &EmaModel<DiffusionPolicy>,
                optimizer: &dyn Fn(&std::path::Path) -> Result<(), String>,
                rng: &ChaCha8Rng,
                step: usize,
                losses: &[f32]|
     -> Result<(), PolicyError> {
        let Some(c) = checkpoints else { return Ok(()) };
        sp_policy::checkpoint::write_dir_atomically(&c.dir.join("state"), |tmp| {
            policy.valid().save(&tmp.join("policy"))?;
            ema.model().save(&tmp.join("ema"))?;
            let optimizer_path = tmp.join("optimizer.bpk");
            optimizer(&optimizer_path).map_err(|e| state_error(&optimizer_path, e))?;
            let state = RunState {
                step,
                rng_word_pos: rng.get_word_pos().to_string(),
                ema_step: ema.optimization_step(),
                losses: losses.to_vec(),
                config: config.clone(),
                param_ids: param_ids(policy),
            };
            let state_path = tmp.join("state.json");
            let json = serde_json::to_string(&state).map_err(|e| state_error(&state_path, e))?;
            std::fs::write(&state_path, json).map_err(|e| state_error(&state_path, e))
        })
    };
    if let Some(bar) = progress {
        bar.set_length(config.steps as u64);
        bar.set_position(first_step as u64);
        bar.set_style(
            ProgressStyle::with_template("{msg} [{bar:30}] {pos}/{len} steps {per_sec} eta {eta}")
                .unwrap_or_else(|_| ProgressStyle::default_bar()),
        );
    }
    let start = Instant::now();
    let last = config.stop_at.unwrap_or(config.steps).min(config.steps);
    for step in first_step..last {
        let (value, grads) = if config.workers > 1 {
            let indices = data.sample_indices(config.batch_size, &mut rng);
            sharded_gradients(
                &policy,
                data,
                &indices,
                config.workers,
                config.noise_samples,
                &mut rng,
            )?
        } else {
            // On this thread, from the run's own stream (not a shard seed drawn from it): one
            // worker keeps the random stream, and the resumable states, of runs before workers.
            let (obs, actions) = data.sample_batch(config.batch_size, &mut rng, &device);
            let loss = policy.loss(&obs, actions, config.noise_samples, &mut rng)?;
            let value = loss.clone().into_scalar::<f32>();
            (value, GradientsParams::from_grads(loss.backward(), &policy))
        };
        if !value.is_finite() {
            return Err(PolicyError::Data {
                field: "loss".into(),
                reason: format!("became {value} at step {step}"),
            });
        }
        policy = optimizer.step(schedule.lr(step), policy, grads);
        ema.update(&policy);
        losses.push(value);
        if let Some(bar) = progress {
            bar.set_message(format!("loss {value:.4}"));
            bar.inc(1);
            // Logs and CI transcripts get a line every 10% where no bar is drawn.
            if bar.is_hidden() && (step + 1) % (config.steps / 10).max(1) == 0 {
                let elapsed = start.elapsed().as_secs_f64();
                let rate = (step + 1 - first_step) as f64 / elapsed.max(1e-9);
                eprintln!(
                    "step {}/{}: loss {value:.4}, {rate:.2} steps/s, eta {:.0} s",
                    step + 1,
                    config.steps,
                    (config.steps - step - 1) as f64 / rate
                );
            }
        }
        if let Some(c) = checkpoints
            && ((step + 1) % c.every.max(1) == 0 || step + 1 == config.steps)
        {
            let write_optimizer = |path: &std::path::Path| optimizer.save(path).map_err(|e| e.to_string());
            save(&policy, &ema, &write_optimizer, &rng, step + 1, &losses)?;
        }
        if let Some(p) = periodic.as_mut()
            && (step + 1) % p.every.max(1) == 0
        {
            (p.run)(step + 1, ema.model())?;
        }
    }
    let wall_secs = start.elapsed().as_secs_f64();
    let report = FitReport {
        samples_per_sec: ((last - first_step) * config.batch_size) as f64 / wall_secs.max(1e-9),
        losses,
        resumed_from: first_step,
        wall_secs,
    };
    Ok((policy, ema, report))
}
