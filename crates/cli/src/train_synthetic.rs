//! `stereopolicy train-synthetic`: the largest job that runs before the benchmark exists. Trains
//! a low-dim diffusion policy on synthetic reaching trajectories, prints its loss curve, and
//! measures how far sampled chunks land from the expert's on held-out trajectories.

use std::fs;
use std::io::Write;
use std::path::PathBuf;

use anyhow::Context;
use burn::prelude::*;
use clap::Args;
use indicatif::ProgressBar;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde_json::json;
use sp_diffusion::{PredictionType, SchedulerConfig, UnetPreset};
use sp_policy::{LinearNormalizer, LowDimPolicy, LowDimPolicyConfig};
use sp_train::synthetic::{ACTION_DIM, OBS_DIM};
use sp_train::{FitConfig, SyntheticTrajectories, fit_low_dim};

use crate::plot::ascii_log_curve;

#[derive(Args)]
pub struct TrainSyntheticArgs {
    /// Training trajectories.
    #[arg(long, default_value_t = 32)]
    episodes: usize,
    /// Held-out trajectories for evaluation.
    #[arg(long, default_value_t = 8)]
    eval_episodes: usize,
    #[arg(long, default_value_t = 32)]
    episode_len: usize,
    #[arg(long, default_value_t = 1500)]
    steps: usize,
    #[arg(long, default_value_t = 64)]
    batch_size: usize,
    /// Peak learning rate (the paper uses 1e-4 over far longer runs).
    #[arg(long, default_value_t = 1e-3)]
    lr: f64,
    #[arg(long, default_value_t = 100)]
    warmup_steps: usize,
    #[arg(long, default_value = "cpu-small")]
    preset: UnetPreset,
    /// What the network predicts: epsilon (Diffusion Policy's default) or sample.
    #[arg(long, default_value = "epsilon", value_parser = parse_prediction)]
    prediction: PredictionType,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Output folder for metrics.jsonl and summary.json.
    #[arg(long, default_value = "out/train-synthetic")]
    out: PathBuf,
}

fn parse_prediction(s: &str) -> Result<PredictionType, String> {
    match s {
        "epsilon" => Ok(PredictionType::Epsilon),
        "sample" => Ok(PredictionType::Sample),
        other => Err(format!("unknown prediction type `{other}` (epsilon or sample)")),
    }
}

pub fn run(args: TrainSyntheticArgs) -> anyhow::Result<()> {
    let device = Device::flex();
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
    let mut config = LowDimPolicyConfig::new(OBS_DIM, ACTION_DIM, args.preset);
    config.scheduler.prediction_type = args.prediction;
    let policy = LowDimPolicy::new(
        config.clone(),
        obs_norm,
        act_norm.clone(),
        &device.clone().autodiff(),
    )?;
    println!(
        "train-synthetic: {} windows from {} trajectories, UNet {:?} ({} parameters), {} steps of batch {}",
        train.len(),
        args.episodes,
        config.down_dims,
        policy.unet.num_params(),
        args.steps,
        args.batch_size
    );
    let fit = FitConfig {
        steps: args.steps,
        batch_size: args.batch_size,
        lr: args.lr,
        warmup_steps: args.warmup_steps,
        seed: args.seed,
        ..FitConfig::default()
    };
    let bar = ProgressBar::new(args.steps as u64);
    let (_, ema, report) = fit_low_dim(policy, &train, &fit, Some(&bar))?;
    bar.finish();

    println!(
        "\nloss (log scale, mean per bin):\n{}",
        ascii_log_curve(&report.losses, 60, 10)
    );
    let mut rows = Vec::new();
    let indices: Vec<usize> = (0..held_out.len()).collect();
    let (obs, actions) = held_out.batch(&indices, &device);
    for (name, scheduler) in [
        ("DDPM-100", config.scheduler.clone()),
        (
            "DDIM-16",
            SchedulerConfig {
                prediction_type: args.prediction,
                ..SchedulerConfig::ddim(16)
            },
        ),
    ] {
        let policy = ema.model().clone().with_scheduler(scheduler)?;
        let mut rng = ChaCha8Rng::seed_from_u64(args.seed + 7);
        let sampled = policy.sample(obs.clone(), &mut rng)?;
        let err = (act_norm.normalize(sampled) - act_norm.normalize(actions.clone()))
            .abs()
            .mean()
            .into_scalar::<f32>();
        rows.push((name, err));
    }
    println!(
        "held-out chunks ({} windows): mean abs error in normalised units",
        held_out.len()
    );
    println!("| sampler  | error  |\n|----------|--------|");
    for (name, err) in &rows {
        println!("| {name:<8} | {err:.4} |");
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
        "fit": fit,
        "wall_secs": report.wall_secs,
        "samples_per_sec": report.samples_per_sec,
        "held_out_error": rows.iter().map(|(n, e)| json!({"sampler": n, "mean_abs_error": e})).collect::<Vec<_>>(),
    });
    fs::write(
        args.out.join("summary.json"),
        serde_json::to_string_pretty(&summary)?,
    )?;
    println!("wrote {}", args.out.display());
    Ok(())
}
