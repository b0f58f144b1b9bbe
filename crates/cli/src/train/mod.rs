//! `stereopolicy train`: a diffusion policy on a recorded dataset, one code path for every
//! encoder variant, from a recipe (preset, then `--config` file, then flags; [`crate::recipe`]).
//! Writes the resolved recipe first (a killed run resumes from it), then the EMA policy as a
//! checkpoint, metrics as JSONL and the loss curve as PNG.

use std::path::{Path, PathBuf};

use anyhow::Context;
use burn::prelude::*;
use indicatif::ProgressBar;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use sp_data::Dataset;
use sp_data::sampler::split_episodes;
use sp_policy::DiffusionPolicy;
use sp_policy::encoder::{Backbone, EncoderVariant, VitRole};
use sp_train::{BatchSource, Checkpointing, CosineWithWarmup, DatasetSource, FitConfig, FitHooks, fit};

use crate::args::{SceneArgs, kebab};
use crate::periodic_eval::PeriodicEval;
use crate::recipe::{self, Given, TrainingFlags};

mod feature_files;
#[cfg(test)]
mod tests;
mod train_recipe;

pub use train_recipe::{TrainRecipe, check_resumable, resolve};

#[derive(clap::Args, Debug, Clone, Serialize)]
pub struct TrainArgs {
    /// The recipe file (with `--resume` and no `--config`: `<out>/recipe.toml`), the preset and
    /// the training fields [recipe: preset, policy.training.*, policy.scheduler.prediction_type].
    #[command(flatten)]
    pub training: TrainingFlags,
    /// A LeRobot v3 dataset (as `collect` writes) [recipe: dataset].
    #[arg(long)]
    pub dataset: Option<PathBuf>,
    /// Names a stereo pair of a dataset not written in our key convention, one flag per view:
    /// `left=KEY,right=KEY` or `side-by-side=KEY` (split at half width), with optional
    /// `view=NAME` (default front), `baseline_m=M`, `intrinsics=FX:FY:CX:CY` [recipe: stereo].
    #[arg(long)]
    pub stereo: Vec<String>,
    /// Observation encoder [default: the recipe's, else stereo; recipe: policy.encoder.variant].
    #[arg(long, value_parser = kebab::<EncoderVariant>)]
    pub variant: Option<EncoderVariant>,
    /// Start from a pretrained network: `resnet18` (torchvision's, in place of the from-scratch
    /// CNN: full width, frozen BatchNorm, ImageNet pixels; `stereo`, `rgb`, `multi-view`),
    /// `edgenext-small` (timm's EdgeNeXt-S in its place, ImageNet pixels; `stereo`), or a
    /// frozen ViT in the stereo encoder in the role `--vit-role` names (`dinov2-vits14`,
    /// `dinov2-vitb14`, `openclip-vitb16`, `siglip-so400m14`) [recipe: the encoder's
    /// backbone_weights / dino.weights / vit_trunk.weights, with the file's sha256].
    #[arg(long, value_parser = kebab::<Backbone>, requires = "backbone_weights")]
    pub backbone: Option<Backbone>,
    /// What a ViT --backbone does: `features` (the frozen feature branch on the external view
    /// beside the CNN, the paper's DINOv2 slot) or `tokens` (the 2D encoder of both images in
    /// place of the CNN, its blocks through the FPN to the token grid: the paper's fig. 7
    /// backbone comparison) [default: features].
    #[arg(long, value_parser = kebab::<VitRole>, requires = "backbone")]
    pub vit_role: Option<VitRole>,
    /// Keep the pretrained CNN of --backbone (`resnet18`, `edgenext-small`) fixed: only the
    /// FPN, the Stereo Transformer (or the spatial softmax and Linear) and the head train
    /// [default: it trains on; recipe: policy.encoder.freeze_backbone].
    #[arg(long, requires = "backbone")]
    pub freeze_backbone: bool,
    /// A local safetensors file of --backbone's weights in its publisher's key names
    /// (torchvision; timm; facebookresearch/dinov2 or transformers; open_clip, alone or a whole CLIP
    /// file; transformers SigLIP); nothing is downloaded.
    #[arg(long, requires = "backbone")]
    pub backbone_weights: Option<PathBuf>,
    /// [default: 0; recipe: run.seed]
    #[arg(long)]
    pub seed: Option<u64>,
    /// Threads sharing each step's batch (data parallelism; Flex alone keeps about one core
    /// busy). The random streams depend on it; the recipe records the number used [default:
    /// this machine's cores, with at least 4 samples each; recipe: run.workers].
    #[arg(long)]
    pub workers: Option<usize>,
    /// Output folder: recipe.toml, checkpoint/ (EMA policy), state/ (resumable),
    /// metrics.jsonl, loss.png.
    #[arg(long)]
    pub out: PathBuf,
    /// Steps between resumable checkpoints of the whole training state [default: 100; recipe:
    /// run.checkpoint_every].
    #[arg(long)]
    pub checkpoint_every: Option<usize>,
    /// Continue the run in `--out` from its last checkpoint (same step, LR, RNG, optimizer).
    #[arg(long)]
    pub resume: bool,
    /// Closed-loop evaluation of the EMA policy every N steps, on the benchmark scene of the
    /// recipe (its task must be the dataset's), on the held-out seeds `eval` uses; rows go to
    /// evals.jsonl and the curve to evals.png. 0: never [default: 0; recipe: run.eval_every].
    #[arg(long)]
    pub eval_every: Option<usize>,
    /// Episodes of each periodic evaluation [default: 20; recipe: run.eval_episodes].
    #[arg(long)]
    pub eval_episodes: Option<usize>,
    /// Seed offset of the periodic evaluations [default: 0, the development seeds; recipe:
    /// run.eval_seed].
    #[arg(long)]
    pub eval_seed: Option<u64>,
    /// The scene of periodic evaluations [recipe: scene].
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
    /// This process's training time and rate (a resumed run's earlier steps not counted).
    pub wall_secs: f64,
    pub samples_per_sec: f64,
    /// The step this process started from (0 unless resumed).
    #[serde(default)]
    pub resumed_from: usize,
    #[serde(skip)]
    pub losses: Vec<f32>,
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
        total += policy.loss(&obs, actions, &mut rng)?.into_scalar::<f32>();
    }
    Ok(total / batches.max(1) as f32)
}

/// Trains the policy of `recipe` on `dataset` into `out` (`resume`: from its last checkpoint).
pub fn train(
    recipe: &TrainRecipe,
    dataset: &Dataset,
    out: &Path,
    resume: bool,
) -> anyhow::Result<TrainOutcome> {
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    if resume {
        check_resumable(recipe, out)?;
    }
    recipe::write(out, recipe, "train")?;
    let config = &recipe.policy;
    let views = dataset.stereo_views();
    let (train_eps, val_eps) = split_episodes(dataset.episodes.len(), 0.1);
    let source = |eps: &[usize]| {
        DatasetSource::new(
            dataset,
            eps,
            &views,
            config.encoder.reads_depth(),
            [config.horizon, config.obs_steps, config.action_steps],
        )
    };
    let (train_source, val_source) = (source(&train_eps)?, source(&val_eps)?);
    let (state_norm, action_norm) = train_source.normalizers()?;
    let device = Device::flex().autodiff();
    device.seed(recipe.run.seed);
    let policy = DiffusionPolicy::new(config.clone(), state_norm, action_norm, &device)?;
    // A resumed run's weights come from its state; only a fresh one reads the pretrained files.
    let policy = if resume && out.join("state").exists() {
        policy
    } else {
        policy.load_pretrained()?
    };
    let feature_caches = feature_files::attach(&policy, &dataset.root);
    let fit_config = FitConfig {
        seed: recipe.run.seed,
        workers: recipe.workers(),
        stop_at: None,
    };
    let training = &config.training;
    let bar = ProgressBar::new(training.steps as u64);
    bar.set_message(format!("train {}", crate::args::kebab_name(&config.variant())));
    let checkpoints = Checkpointing {
        dir: out.to_path_buf(),
        every: recipe.run.checkpoint_every,
        resume,
    };
    let mut periodic = match recipe.run.eval_every {
        0 => None,
        _ => Some(PeriodicEval::new(
            dataset,
            &recipe.scene,
            recipe.run.eval_episodes,
            recipe.run.eval_seed,
            out,
            &bar,
        )?),
    };
    let hooks = FitHooks {
        progress: Some(&bar),
        checkpoints: Some(&checkpoints),
        periodic: periodic.as_mut().map(|p| p.hook(recipe.run.eval_every)),
    };
    let (_, ema, report) = fit(policy, &train_source, &fit_config, hooks)?;
    bar.finish();
    let val = if val_source.is_empty() {
        &train_source as &dyn BatchSource
    } else {
        &val_source
    };
    let validation_loss = mean_loss(ema.model(), val, 4, training.batch_size, &Device::flex())?;
    feature_files::persist(&feature_caches);
    let checkpoint = out.join("checkpoint");
    ema.model().save(&checkpoint)?;
    if let Some(scene) = crate::scene_record::read(&dataset.root.join(crate::scene_record::DATASET_FILE))? {
        crate::scene_record::write(&checkpoint.join(crate::scene_record::CHECKPOINT_FILE), &scene)?;
    }
    crate::camera_record::write(&checkpoint, &recipe.stereo)?;
    write_metrics(
        &out.join("metrics.jsonl"),
        &report.losses,
        &CosineWithWarmup::from(training),
    )?;
    let colour = crate::figure::method_colour(config.variant());
    crate::figure::log_curves(
        &out.join("loss"),
        &format!(
            "Training loss ({} steps of batch {})",
            training.steps, training.batch_size
        ),
        "training step",
        "loss (MSE, log scale)",
        &[
            crate::figure::Series::binned_loss("training (mean per bin)", &report.losses, colour),
            crate::figure::Series::marker(
                "validation (EMA policy, end)",
                training.steps,
                f64::from(validation_loss),
                crate::figure::PALETTE[4],
            ),
        ],
    )?;
    let tail = &report.losses[report.losses.len().saturating_sub(50)..];
    Ok(TrainOutcome {
        checkpoint,
        variant: config.variant(),
        steps: training.steps,
        final_loss: tail.iter().sum::<f32>() / tail.len().max(1) as f32,
        validation_loss,
        wall_secs: report.wall_secs,
        samples_per_sec: report.samples_per_sec,
        resumed_from: report.resumed_from,
        losses: report.losses,
    })
}

/// One JSON object per step: step, loss, learning rate.
fn write_metrics(path: &Path, losses: &[f32], schedule: &CosineWithWarmup) -> anyhow::Result<()> {
    let rows = losses
        .iter()
        .enumerate()
        .map(|(step, loss)| serde_json::json!({"step": step, "loss": loss, "lr": schedule.lr(step)}));
    crate::jsonl::write_atomically(path, rows)
}

pub fn run(args: TrainArgs, given: &Given) -> anyhow::Result<()> {
    let (recipe, dataset) = resolve(&args, given)?;
    let outcome = train(&recipe, &dataset, &args.out, args.resume)?;
    println!("{}", serde_json::to_string_pretty(&outcome)?);
    println!(
        "outputs in {}: recipe.toml, checkpoint/, state/, metrics.jsonl, loss.png",
        args.out.display()
    );
    Ok(())
}
