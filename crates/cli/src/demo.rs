//! `stereopolicy demo`: the project's main job on a fresh machine. Collects expert
//! demonstrations on a benchmark task, trains StereoPolicy-DP and the RGB baseline with the same
//! recipe, evaluates both (and the expert) on the same held-out seeds, prints a table and writes
//! a report (Markdown + PNG plots + rollout sheets).

use std::fmt::Write as _;
use std::path::PathBuf;

use anyhow::Context;
use burn::prelude::Device;
use sp_data::LeRobotDataset;
use sp_diffusion::{PredictionType, SchedulerConfig};
use sp_eval::aim::{median_abs, reach_aim_errors};
use sp_eval::evaluate_expert;
use sp_policy::DiffusionPolicy;
use sp_policy::encoder::{EncoderPreset, EncoderVariant};
use sp_sim::TaskKind;

use crate::args::SceneArgs;
use crate::eval::{EVAL_DDIM_STEPS, EvalArgs, eval};
use crate::train::{TrainArgs, TrainOutcome, train};

#[derive(clap::Args, Debug)]
pub struct DemoArgs {
    #[command(flatten)]
    pub scene: SceneArgs,
    /// Expert demonstrations to record (1000 on `reach` take 20 s).
    #[arg(long, default_value_t = 1000)]
    pub episodes: usize,
    /// Training steps per method. Stereo reads depth only after about 1500 steps of batch 16
    /// on `reach` (success 40% / 80% / 95% on 20 held-out seeds at 500 / 1000 / 1500).
    #[arg(long, default_value_t = 2000)]
    pub steps: usize,
    /// 16: at the same samples per second, twice the updates of batch 32 (1200 steps of 32
    /// reached 86%, 2000 of 16 96%, in the same time).
    #[arg(long, default_value_t = 16)]
    pub batch_size: usize,
    /// Noise draws per observation in each training loss.
    #[arg(long, default_value_t = 1)]
    pub noise_samples: usize,
    /// What the UNet predicts: `epsilon` or `sample` (see `train --prediction`).
    #[arg(long, default_value = "sample", value_parser = crate::args::kebab::<PredictionType>)]
    pub prediction: PredictionType,
    /// Held-out evaluation episodes per method.
    #[arg(long, default_value_t = 50)]
    pub eval_episodes: usize,
    #[arg(long, default_value = "out/demo")]
    pub out: PathBuf,
    /// A minute-long smoke run (tests use it): few demos, steps and evaluation episodes.
    #[arg(long)]
    pub quick: bool,
}

/// The demo's recipe, the same for every method.
const LEARNING_RATE: f64 = 3e-4;

struct MethodResult {
    name: &'static str,
    train: Option<TrainOutcome>,
    success: f64,
    stderr: f64,
    /// Policies: success within the first chunk (Ta steps), from the first observation alone.
    /// None for the expert, which acts closed loop at every step.
    first_chunk: Option<f64>,
    /// Policies on `reach`: median depth error of the first chunk's aim, in target radii
    /// (`sp_eval::aim`; about 2 when depth-blind).
    aim_depth: Option<f64>,
}

pub fn run(mut args: DemoArgs) -> anyhow::Result<()> {
    if args.quick {
        (args.episodes, args.steps, args.eval_episodes) = (8, 10, 3);
    }
    let started = std::time::Instant::now();
    let out = &args.out;
    if out.exists() {
        std::fs::remove_dir_all(out).with_context(|| format!("clearing {}", out.display()))?;
    }
    std::fs::create_dir_all(out)?;
    let task = args.scene.task.name();
    println!(
        "demo: task {task}, {} demonstrations, {} training steps per method, {} held-out episodes",
        args.episodes, args.steps, args.eval_episodes
    );

    let env_config = args.scene.env_config(false);
    let data_dir = out.join("data");
    let collected = crate::collect::collect(&env_config, args.episodes, 0, 2, &data_dir)?;
    println!(
        "collected {} episodes ({} frames) in {:.0} s",
        collected.episodes, collected.frames, collected.seconds
    );
    let dataset = LeRobotDataset::open(&data_dir, None)?;

    let expert = evaluate_expert(&env_config, args.eval_episodes, 0)?;
    let mut results = vec![MethodResult {
        name: "expert (scripted, privileged state)",
        train: None,
        success: expert.success_rate,
        stderr: expert.stderr,
        first_chunk: None,
        aim_depth: None,
    }];
    for (variant, name) in [
        (EncoderVariant::Stereo, "StereoPolicy-DP"),
        (EncoderVariant::Rgb, "RGB-DP"),
    ] {
        let dir = out.join(format!("{variant:?}").to_lowercase());
        let train_args = TrainArgs {
            dataset: data_dir.clone(),
            variant,
            preset: EncoderPreset::CpuSmall,
            steps: args.steps,
            batch_size: args.batch_size,
            lr: LEARNING_RATE,
            warmup_steps: (args.steps / 10).min(100),
            seed: 0,
            noise_samples: args.noise_samples,
            workers: None,
            prediction: args.prediction,
            out: dir.clone(),
            checkpoint_every: 100,
            resume: false,
            eval_every: 0,
            eval_episodes: 0,
            scene: args.scene.clone(),
        };
        let outcome = train(&train_args, &dataset)?;
        println!(
            "{name}: trained {} steps in {:.0} s ({:.1} samples/s), loss {:.4}, validation {:.4}",
            outcome.steps,
            outcome.wall_secs,
            outcome.samples_per_sec,
            outcome.final_loss,
            outcome.validation_loss
        );
        let eval_args = EvalArgs {
            checkpoint: Some(outcome.checkpoint.clone()),
            server: None,
            api_key: None,
            scene: args.scene.clone(),
            episodes: args.eval_episodes,
            seed: 0,
            scheduler: SchedulerConfig::ddim(EVAL_DDIM_STEPS),
            out: dir.join("eval"),
        };
        let report = eval(&eval_args, name)?;
        println!(
            "{name}: success {:.1}% +- {:.1}",
            100.0 * report.success_rate,
            100.0 * report.stderr
        );
        let aim_depth = if args.scene.task == TaskKind::Reach {
            let policy = DiffusionPolicy::load(&outcome.checkpoint, &Device::flex())?
                .with_scheduler(SchedulerConfig::ddim(EVAL_DDIM_STEPS))?;
            let errors = reach_aim_errors(&policy, &env_config, args.eval_episodes, 0)?;
            std::fs::write(dir.join("eval/aim.json"), serde_json::to_string_pretty(&errors)?)?;
            Some(median_abs(errors.iter().map(|e| e.depth)))
        } else {
            None
        };
        results.push(MethodResult {
            name,
            train: Some(outcome),
            success: report.success_rate,
            stderr: report.stderr,
            first_chunk: Some(report.success_within(sp_policy::DEFAULT_ACTION_STEPS)),
            aim_depth,
        });
    }
    let wall = started.elapsed().as_secs_f64();
    let table = table(task, collected.episodes, &results);
    println!(
        "\n{table}\ntotal wall time {:.1} min; report in {}",
        wall / 60.0,
        out.join("report.md").display()
    );
    write_report(&args, &results, &table, wall)?;
    Ok(())
}

fn table(task: &str, demos: usize, results: &[MethodResult]) -> String {
    let mut t = String::from(
        "| task | demos | method | success | +- stderr | within the first chunk | first-chunk depth error (radii) | train time |\n|---|---|---|---|---|---|---|---|\n",
    );
    for r in results {
        let time = r
            .train
            .as_ref()
            .map_or("-".to_string(), |o| format!("{:.1} min", o.wall_secs / 60.0));
        let _ = writeln!(
            t,
            "| {task} | {demos} | {} | {:.1}% | {:.1} | {} | {} | {time} |",
            r.name,
            100.0 * r.success,
            100.0 * r.stderr,
            r.first_chunk
                .map_or("-".to_string(), |f| format!("{:.1}%", 100.0 * f)),
            r.aim_depth.map_or("-".to_string(), |d| format!("{d:.2}"))
        );
    }
    t
}

fn write_report(args: &DemoArgs, results: &[MethodResult], table: &str, wall: f64) -> anyhow::Result<()> {
    let out = &args.out;
    const COLOURS: [[u8; 3]; 3] = [[120, 120, 120], [30, 90, 200], [220, 120, 30]];
    let curves: Vec<(&[f32], [u8; 3])> = results
        .iter()
        .zip(COLOURS)
        .filter_map(|(r, c)| r.train.as_ref().map(|t| (t.losses.as_slice(), c)))
        .collect();
    sp_sim::sheet::write_png(
        &crate::plot::png_log_curves(&curves, [300, 500]),
        &out.join("loss.png"),
    )?;
    let bars: Vec<(f64, f64, [u8; 3])> = results
        .iter()
        .zip(COLOURS)
        .map(|(r, c)| (r.success, r.stderr, c))
        .collect();
    sp_sim::sheet::write_png(
        &crate::plot::png_bars(&bars, [240, 300]),
        &out.join("success.png"),
    )?;
    let mut md = format!(
        "# StereoPolicy demo: {task}\n\n{table}\nTotal wall time: {:.1} min on this machine. Command: `stereopolicy demo --task {task} --episodes {} --steps {} --batch-size {} --prediction {} --eval-episodes {}`. Both policies: cpu-small presets, AdamW lr {LEARNING_RATE:e}, EMA, DDIM-{EVAL_DDIM_STEPS} at evaluation.\n\n",
        wall / 60.0,
        args.episodes,
        args.steps,
        args.batch_size,
        crate::args::kebab_name(&args.prediction),
        args.eval_episodes,
        task = args.scene.task.name()
    );
    if args.scene.task == TaskKind::Reach {
        md.push_str("First-chunk depth error: where the chunk sampled from the first observation aims (its last action), along the left camera's optical axis, median over the held-out seeds in target radii; a depth-blind policy scores about 2 on this rig. Per seed in `<method>/eval/aim.json`.\n\n");
    }
    md.push_str("![success rates: expert (grey), StereoPolicy-DP (blue), RGB-DP (orange); bars are +- one standard error](success.png)\n\n");
    md.push_str("![training loss (log scale): StereoPolicy-DP (blue), RGB-DP (orange)](loss.png)\n\n");
    for r in results.iter().filter(|r| r.train.is_some()) {
        let dir = r
            .train
            .as_ref()
            .and_then(|t| t.checkpoint.parent())
            .map(|p| p.to_path_buf())
            .unwrap_or_default();
        let rel = dir.strip_prefix(out).unwrap_or(&dir).display().to_string();
        let _ = writeln!(
            md,
            "## {}\n\nRollouts (first, middle, last frame of the left external camera; green border: success, red: failure):\n\n![]({rel}/eval/rollouts.png)\n",
            r.name
        );
        if let Some(t) = &r.train {
            let _ = writeln!(
                md,
                "Training: {} steps, {:.1} samples/s, final loss {:.4}, validation loss {:.4}. Checkpoint `{rel}/checkpoint`.\n",
                t.steps, t.samples_per_sec, t.final_loss, t.validation_loss
            );
        }
    }
    std::fs::write(out.join("report.md"), md)?;
    Ok(())
}
