//! `stereopolicy train`: a diffusion policy on a recorded dataset, one code path for every
//! encoder variant. Writes the EMA policy as a checkpoint, metrics as JSONL, the loss curve as
//! PNG.

use std::path::{Path, PathBuf};

use anyhow::Context;
use burn::prelude::*;
use indicatif::ProgressBar;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use sp_data::LeRobotDataset;
use sp_data::sampler::split_episodes;
use sp_diffusion::{PredictionType, UnetPreset};
use sp_policy::encoder::{EncoderConfig, EncoderPreset, EncoderVariant};
use sp_policy::{DiffusionPolicy, PolicyConfig};
use sp_train::{BatchSource, Checkpointing, DatasetSource, FitConfig, FitHooks, fit};

use crate::args::{SceneArgs, kebab};
use crate::periodic_eval::PeriodicEval;

#[derive(clap::Args, Debug, Clone)]
pub struct TrainArgs {
    /// A LeRobot v3 dataset (as `collect` writes).
    #[arg(long)]
    pub dataset: PathBuf,
    #[arg(long, default_value = "stereo", value_parser = kebab::<EncoderVariant>)]
    pub variant: EncoderVariant,
    #[arg(long, default_value = "cpu-small", value_parser = kebab::<EncoderPreset>)]
    pub preset: EncoderPreset,
    #[arg(long, default_value_t = 1000)]
    pub steps: usize,
    #[arg(long, default_value_t = 32)]
    pub batch_size: usize,
    #[arg(long, default_value_t = 3e-4)]
    pub lr: f64,
    #[arg(long, default_value_t = 100)]
    pub warmup_steps: usize,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Threads sharing each step's batch (data parallelism; Flex alone keeps about one core
    /// busy). Default: this machine's cores, with at least 4 samples each. The random streams depend
    /// on it, so give it to repeat a run exactly elsewhere.
    #[arg(long)]
    pub workers: Option<usize>,
    /// Noise draws per observation in each loss (the encoder runs once per observation).
    #[arg(long, default_value_t = 1)]
    pub noise_samples: usize,
    /// What the UNet is trained to predict: `sample` (the clean action chunk) or `epsilon` (the
    /// added noise, Diffusion Policy's default). At CPU budgets sample learns to use the
    /// observation far sooner: stereo cpu-small on `reach` (session 3's data) after 650 steps,
    /// 76% vs 16%.
    #[arg(long, default_value = "sample", value_parser = kebab::<PredictionType>)]
    pub prediction: PredictionType,
    /// Output folder: checkpoint/ (EMA policy), state/ (resumable), metrics.jsonl, loss.png.
    #[arg(long)]
    pub out: PathBuf,
    /// Steps between resumable checkpoints of the whole training state.
    #[arg(long, default_value_t = 100)]
    pub checkpoint_every: usize,
    /// Continue the run in `--out` from its last checkpoint (same step, LR, RNG, optimizer).
    #[arg(long)]
    pub resume: bool,
    /// Closed-loop evaluation of the EMA policy every N steps, on the benchmark scene the scene
    /// flags give (its task must be the dataset's), on the held-out seeds `eval` uses; rows go
    /// to evals.jsonl and the curve to evals.png. 0: never.
    #[arg(long, default_value_t = 0)]
    pub eval_every: usize,
    /// Episodes of each periodic evaluation.
    #[arg(long, default_value_t = 20)]
    pub eval_episodes: usize,
    #[command(flatten)]
    pub scene: SceneArgs,
}

#[derive(Debug, Clone, Serialize)]
pub struct TrainOutcome {
    pub checkpoint: PathBuf,
    pub variant: EncoderVariant,
    pub steps: usize,
    pub final_loss: f32,
    pub validation_loss: f32,
    pub wall_secs: f64,
    pub samples_per_sec: f64,
    #[serde(skip)]
    pub losses: Vec<f32>,
}

/// The camera views of a dataset: the `<view>` of every `<view>_left` image key.
pub fn dataset_views(dataset: &LeRobotDataset) -> Vec<String> {
    dataset
        .spec
        .cameras
        .iter()
        .filter_map(|c| {
            c.key
                .strip_prefix(sp_data::lerobot::IMAGE_PREFIX)?
                .strip_suffix("_left")
                .map(str::to_string)
        })
        .collect()
}

/// One worker per core, each with at least 4 samples of the batch: on a many-core machine
/// shards of one or two samples would leave each GEMM a handful of rows (not measured here,
/// where 2 cores give 2 workers for any batch of 8 or more).
pub fn default_workers(batch_size: usize) -> usize {
    let cores = std::thread::available_parallelism().map_or(1, usize::from);
    cores.clamp(1, (batch_size / 4).max(1))
}

/// Mean denoising loss of `policy` over `batches` fixed batches of `source`.
fn mean_loss(
    policy: &DiffusionPolicy,
    source: &dyn BatchSource,
    batches: usize,
    batch_size: usize,
    device: &Device,
) -> anyhow::Result<f32> {
    let mut rng = ChaCha8Rng::seed_from_u64(12345);
    let mut total = 0.0;
    for _ in 0..batches {
        let (obs, actions) = source.sample_batch(batch_size, &mut rng, device);
        total += policy.loss(&obs, actions, 1, &mut rng)?.into_scalar::<f32>();
    }
    Ok(total / batches.max(1) as f32)
}

pub fn train(args: &TrainArgs, dataset: &LeRobotDataset) -> anyhow::Result<TrainOutcome> {
    let views = dataset_views(dataset);
    let [h, w] = dataset
        .spec
        .cameras
        .first()
        .context("the dataset has no cameras")?
        .size;
    let encoder = EncoderConfig::preset(args.variant, args.preset, views.len(), [h, w]);
    let (ds, da) = (dataset.spec.state_names.len(), dataset.spec.action_names.len());
    let mut config = PolicyConfig::new(encoder, ds, da, UnetPreset::CpuSmall);
    config.scheduler.prediction_type = args.prediction;
    let (train_eps, val_eps) = split_episodes(dataset.episodes.len(), 0.1);
    let source = |eps: &[usize]| {
        DatasetSource::new(
            dataset,
            eps,
            &views,
            config.horizon,
            config.obs_steps,
            config.action_steps,
        )
    };
    let (train_source, val_source) = (source(&train_eps)?, source(&val_eps)?);
    let (state_norm, action_norm) = train_source.normalizers()?;
    let device = Device::flex().autodiff();
    device.seed(args.seed);
    let policy = DiffusionPolicy::new(config, state_norm, action_norm, &device)?;
    let fit_config = FitConfig {
        steps: args.steps,
        batch_size: args.batch_size,
        lr: args.lr,
        warmup_steps: args.warmup_steps,
        seed: args.seed,
        noise_samples: args.noise_samples,
        workers: args.workers.unwrap_or_else(|| default_workers(args.batch_size)),
        ..FitConfig::default()
    };
    let bar = ProgressBar::new(args.steps as u64);
    bar.set_message(format!("train {:?}", args.variant));
    let checkpoints = Checkpointing {
        dir: args.out.clone(),
        every: args.checkpoint_every,
        resume: args.resume,
    };
    let mut periodic = match args.eval_every {
        0 => None,
        _ => Some(PeriodicEval::new(
            dataset,
            &args.scene,
            args.eval_episodes,
            &args.out,
            &bar,
        )?),
    };
    let hooks = FitHooks {
        progress: Some(&bar),
        checkpoints: Some(&checkpoints),
        periodic: periodic.as_mut().map(|p| p.hook(args.eval_every)),
    };
    let (_, ema, report) = fit(policy, &train_source, &fit_config, hooks)?;
    bar.finish();
    let plain = Device::flex();
    let val = if val_source.is_empty() {
        &train_source as &dyn BatchSource
    } else {
        &val_source
    };
    let validation_loss = mean_loss(ema.model(), val, 4, args.batch_size, &plain)?;

    std::fs::create_dir_all(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
    let checkpoint = args.out.join("checkpoint");
    ema.model().save(&checkpoint)?;
    write_metrics(&args.out.join("metrics.jsonl"), &report.losses, &fit_config)?;
    let plot = crate::plot::png_log_curves(&[(&report.losses, [30, 90, 200])], [240, 400]);
    sp_sim::sheet::write_png(&plot, &args.out.join("loss.png"))?;
    let tail = &report.losses[report.losses.len().saturating_sub(50)..];
    Ok(TrainOutcome {
        checkpoint,
        variant: args.variant,
        steps: args.steps,
        final_loss: tail.iter().sum::<f32>() / tail.len().max(1) as f32,
        validation_loss,
        wall_secs: report.wall_secs,
        samples_per_sec: report.samples_per_sec,
        losses: report.losses,
    })
}

/// One JSON object per step: step, loss, learning rate.
fn write_metrics(path: &Path, losses: &[f32], config: &FitConfig) -> anyhow::Result<()> {
    let schedule = sp_train::CosineWithWarmup {
        base_lr: config.lr,
        warmup_steps: config.warmup_steps,
        total_steps: config.steps,
    };
    let rows = losses
        .iter()
        .enumerate()
        .map(|(step, loss)| serde_json::json!({"step": step, "loss": loss, "lr": schedule.lr(step)}));
    crate::jsonl::write_atomically(path, rows)
}

pub fn run(args: TrainArgs) -> anyhow::Result<()> {
    let dataset = LeRobotDataset::open(&args.dataset, None)?;
    let outcome = train(&args, &dataset)?;
    println!("{}", serde_json::to_string_pretty(&outcome)?);
    Ok(())
}
