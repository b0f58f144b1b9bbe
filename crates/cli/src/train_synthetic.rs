//! `stereopolicy train-synthetic`: the largest job that runs before the benchmark exists. Trains
//! a low-dim diffusion policy on synthetic reaching trajectories, prints its loss curve, and
//! measures how far sampled chunks land from the expert's on held-out trajectories.

use std::fs;
use std::io::Write;
use std::path::PathBuf;

use crate::args::kebab;
use anyhow::Context;
use burn::prelude::*;
use clap::Args;
use indicatif::ProgressBar;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde_json::json;
use sp_diffusion::{PredictionType, SchedulerConfig};
use sp_policy::encoder::EncoderVariant;
use sp_policy::{DataShape, DiffusionPolicy, LinearNormalizer, PolicyConfig, PolicyPreset};
use sp_train::synthetic::{ACTION_DIM, OBS_DIM};
use sp_train::{BatchSource, FitConfig, FitHooks, SyntheticTrajectories, fit};

use crate::plot::ascii_log_curve;

#[derive(Args)]
pub struct TrainSyntheticArgs {
    /// Training trajectories.
    #[arg(long, default_value_t = 16)]
    episodes: usize,
    /// Held-out trajectories for evaluation.
    #[arg(long, default_value_t = 8)]
    eval_episodes: usize,
    #[arg(long, default_value_t = 32)]
    episode_len: usize,
    #[arg(long, default_value_t = 1000)]
    steps: usize,
    #[arg(long, default_value_t = 32)]
    batch_size: usize,
    /// Peak learning rate (the paper uses 1e-4 over far longer runs).
    #[arg(long, default_value_t = 1e-3)]
    lr: f64,
    #[arg(long, default_value_t = 100)]
    warmup_steps: usize,
    /// The policy preset whose UNet is trained.
    #[arg(long, default_value = "cpu-small", value_parser = kebab::<PolicyPreset>)]
    preset: PolicyPreset,
    /// What the network predicts: epsilon (Diffusion Policy's default) or sample.
    #[arg(long, default_value = "epsilon", value_parser = kebab::<PredictionType>)]
    prediction: PredictionType,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Output folder: metrics.jsonl, summary.json and the EMA policy (policy/).
    #[arg(long, default_value = "out/train-synthetic")]
    out: PathBuf,
}

pub fn run(args: TrainSyntheticArgs) -> anyhow::Result<()> {
    let device = Device::flex();
    device.seed(args.seed); // initial weights
    let (obs_steps, horizon) = (2, 16);
    let train =
        SyntheticTrajectories::generate(args.episodes, args.episode_len, obs_steps, horizon, args.seed);
    let held_out = SyntheticTrajectories::generate(
        args.eval_episodes,
        args.episode_len,
        obs_steps,
        horizon,
        args.seed + 1_000_003,
    );
    let obs_norm = LinearNormalizer::fit("observation.state", train.obs_rows(), OBS_DIM, &[])?;
    let act_norm = LinearNormalizer::fit("action", train.action_rows(), ACTION_DIM, &[])?;
    let mut config = PolicyConfig::preset(
        args.preset,
        EncoderVariant::StateOnly,
        DataShape::state_only(OBS_DIM, ACTION_DIM),
    );
    config.scheduler.prediction_type = args.prediction;
    config.training.steps = args.steps;
    config.training.batch_size = args.batch_size;
    config.training.lr = args.lr;
    config.training.warmup_steps = args.warmup_steps;
    let policy = DiffusionPolicy::new(
        config.clone(),
        obs_norm,
        act_norm.clone(),
        &device.clone().autodiff(),
    )?;
    println!(
        "train-synthetic: {} windows from {} trajectories, UNet {:?} ({} parameters), {} steps of batch {}",
        train.len(),
        args.episodes,
        config.unet.down_dims,
        policy.unet.num_params(),
        args.steps,
        args.batch_size
    );
    let fit_config = FitConfig {
        seed: args.seed,
        ..FitConfig::default()
    };
    let bar = ProgressBar::new(args.steps as u64);
    let (_, ema, report) = fit(
        policy,
        &train,
        &fit_config,
        FitHooks {
            progress: Some(&bar),
            ..FitHooks::default()
        },
    )?;
    bar.finish();

    println!(
        "\nloss (log scale, mean per bin):\n{}",
        ascii_log_curve(&report.losses, 60, 10)
    );
    let mut rows = Vec::new();
    let train_subset: Vec<usize> = (0..train.len()).step_by((train.len() / 256).max(1)).collect();
    let held_out_all: Vec<usize> = (0..held_out.len()).collect();
    let ddim = SchedulerConfig::ddim(16);
    for (split, data, indices) in [
        ("train", &train, &train_subset),
        ("held-out", &held_out, &held_out_all),
    ] {
        let (obs, actions) = data.batch(indices, &device);
        for (sampler, scheduler) in [("DDPM-100", config.scheduler.clone()), ("DDIM-16", ddim.clone())] {
            let policy = ema.model().clone().with_scheduler(scheduler)?;
            let mut rng = ChaCha8Rng::seed_from_u64(args.seed + 7);
            let sampled = policy.sample(&obs, &mut rng)?;
            let err = (act_norm.normalize(sampled) - act_norm.normalize(actions.clone()))
                .abs()
                .mean()
                .into_scalar::<f32>();
            rows.push((split, indices.len(), sampler, err));
        }
    }
    println!("sampled chunks vs the expert's (EMA weights): mean abs error in normalised units");
    println!("| windows        | sampler  | error  |\n|----------------|----------|--------|");
    for (split, n, sampler, err) in &rows {
        println!("| {split:<8} {n:>5} | {sampler:<8} | {err:.4} |");
    }
    println!(
        "\ntrain: {:.1} s, {:.0} samples/s; loss {:.4} -> {:.4}",
        report.wall_secs,
        report.samples_per_sec,
        report.losses.first().copied().unwrap_or(f32::NAN),
        report.losses.iter().rev().take(50).sum::<f32>() / report.losses.len().clamp(1, 50) as f32
    );

    fs::create_dir_all(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
    let metrics_path = args.out.join("metrics.jsonl");
    let mut metrics =
        fs::File::create(&metrics_path).with_context(|| format!("creating {}", metrics_path.display()))?;
    for (step, loss) in report.losses.iter().enumerate() {
        writeln!(metrics, "{}", json!({"step": step, "loss": loss}))?;
    }
    let summary = json!({
        "config": config,
        "fit": fit_config,
        "wall_secs": report.wall_secs,
        "samples_per_sec": report.samples_per_sec,
        "chunk_error": rows
            .iter()
            .map(|(split, n, sampler, err)| json!({"split": split, "windows": n, "sampler": sampler, "mean_abs_error": err}))
            .collect::<Vec<_>>(),
    });
    fs::write(
        args.out.join("summary.json"),
        serde_json::to_string_pretty(&summary)?,
    )?;
    println!("wrote {}", args.out.display());
    Ok(())
}
