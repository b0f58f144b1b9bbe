//! `stereopolicy demo`: the project's main job on a fresh machine. Collects expert
//! demonstrations on a benchmark task, trains StereoPolicy-DP and the RGB baseline with the same
//! recipe, evaluates both (and the expert) on the same held-out seeds, prints a table and writes
//! a report (Markdown + PNG plots + rollout sheets).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::Context;
use serde::{Deserialize, Serialize};
use sp_data::{Dataset, StereoMapping};
use sp_diffusion::PredictionType;
use sp_eval::aloha::AlohaViews;
use sp_eval::evaluate_expert;
use sp_eval::first_chunk::{first_chunk_aims, median_abs};
use sp_policy::encoder::EncoderVariant;
use sp_policy::{PolicyPreset, TrainingConfig};
use sp_sim::aloha::AlohaTask;
use toml::Value;

use crate::args::{SceneArgs, kebab_name};
use crate::eval::{EvalArgs, eval, eval_sampler};
use crate::recipe::{self, Given, Provenance, TrainingFlags};
use crate::train::{TrainOutcome, TrainRecipe, train};

#[derive(clap::Args, Debug, Serialize)]
pub struct DemoArgs {
    /// The recipe file, the preset of both policies and their training fields [recipe:
    /// preset, training.*, prediction].
    #[command(flatten)]
    pub training: TrainingFlags,
    #[command(flatten)]
    pub scene: SceneArgs,
    /// Run on one of LeRobot's ALOHA tasks (`transfer-cube`, `insertion`) in place of `--task`
    /// [recipe: aloha]: gym-aloha's models and scripted experts, the stereo pair on `top`,
    /// 14-D joint actions, 400-step episodes; by default 50 demonstrations (LeRobot's
    /// aloha_sim datasets have 50) at 96x128.
    #[arg(long, value_parser = crate::args::kebab::<AlohaTask>)]
    pub aloha: Option<AlohaTask>,
    /// Expert demonstrations to record [default: 1000, ALOHA 50; recipe: episodes].
    #[arg(long)]
    pub episodes: Option<usize>,
    /// Held-out evaluation episodes per method [default: 50; recipe: eval_episodes].
    #[arg(long)]
    pub eval_episodes: Option<usize>,
    /// Offset of the held-out evaluation seeds [default: 500000, the report seeds, which no
    /// recipe is tuned on; recipe: eval_seed]. Tune on other offsets (`eval --seed`).
    #[arg(long)]
    pub eval_seed: Option<u64>,
    #[arg(long, default_value = "out/demo")]
    pub out: PathBuf,
    /// A minute-long smoke run (tests use it): 8 demos, 10 steps, 3 evaluation episodes (ALOHA:
    /// 2 demos, 2 evaluation episodes).
    #[arg(long)]
    pub quick: bool,
    /// Continue the demo stopped in --out (the same flags): its finished dataset is reused and
    /// each method's training continues from its last checkpoint; refused when the flags
    /// resolve to another recipe. Without it, --out is cleared first.
    #[arg(long)]
    pub resume: bool,
}

/// Everything the demo does: what `--config` reads and `<out>/recipe.toml` holds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DemoRecipe {
    /// Expert demonstrations to record.
    pub episodes: usize,
    /// Held-out evaluation episodes per method (and the expert).
    pub eval_episodes: usize,
    /// Their seed offset (from `sp_eval::EVAL_SEED_BASE`).
    #[serde(default = "report_seed")]
    pub eval_seed: u64,
    /// The preset of both policies.
    pub preset: PolicyPreset,
    /// What both UNets predict.
    pub prediction: PredictionType,
    pub scene: SceneArgs,
    /// One of LeRobot's ALOHA tasks in place of `scene.task` (the scene's image size is kept).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub aloha: Option<AlohaTask>,
    /// The training recipe of both methods.
    pub training: TrainingConfig,
    /// The commit, and the fingerprint of the demonstrations it recorded.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub provenance: Option<Provenance>,
}

impl DemoRecipe {
    /// `reach`, `aloha-insertion`.
    fn task_name(&self) -> String {
        match self.aloha {
            Some(aloha) => aloha.name().to_string(),
            None => self.scene.task.name().to_string(),
        }
    }
}

fn report_seed() -> u64 {
    sp_eval::REPORT_SEED_OFFSET
}

/// The methods the demo compares, by the encoder each policy uses.
const METHODS: [(EncoderVariant, &str); 2] = [
    (EncoderVariant::Stereo, "StereoPolicy-DP"),
    (EncoderVariant::Rgb, "RGB-DP"),
];

/// The demo's recipe: the preset's, then the file's keys, then the flags in `given`.
fn resolve(args: &DemoArgs, given: &Given) -> anyhow::Result<DemoRecipe> {
    let config = args.training.config.as_deref();
    let file = config.map(recipe::read_table).transpose()?;
    let preset = args.training.preset(file.as_ref())?;
    let base = DemoRecipe {
        episodes: if args.aloha.is_some() {
            crate::collect::ALOHA_EPISODES
        } else {
            1000
        },
        eval_episodes: 50,
        eval_seed: report_seed(),
        preset,
        prediction: preset.scheduler().prediction_type,
        scene: SceneArgs {
            image_size: match args.aloha {
                Some(_) => crate::collect::ALOHA_IMAGE_SIZE.to_vec(),
                None => SceneArgs::default().image_size,
            },
            ..SceneArgs::default()
        },
        aloha: None,
        training: preset.training(),
        provenance: None,
    };
    let mut table = recipe::to_table(&base)?;
    let mut file_keys = file.clone();
    if let Some(f) = file_keys.as_mut() {
        // A preset chosen on the command line replaces the file's training recipe.
        if args.training.preset.is_some() {
            recipe::replace_by_flag(f, "training", "--preset");
            recipe::replace_by_flag(f, "prediction", "--preset");
        }
        recipe::merge(&mut table, f.clone());
    }
    recipe::set(&mut table, "preset", recipe::to_value(&preset)?);
    args.training.apply(&mut table, "training", "prediction")?;
    recipe::set(&mut table, "episodes", recipe::to_value(&args.episodes)?);
    recipe::set(
        &mut table,
        "eval_episodes",
        recipe::to_value(&args.eval_episodes)?,
    );
    recipe::set(&mut table, "eval_seed", recipe::to_value(&args.eval_seed)?);
    recipe::set(&mut table, "aloha", recipe::to_value(&args.aloha)?);
    recipe::set_given_scene(&mut table, &args.scene, given)?;
    if args.quick {
        // ALOHA's episodes are 400 steps: fewer of them
        let episodes = if args.aloha.is_some() { 2 } else { 8 };
        for (key, n) in [
            ("episodes", episodes),
            ("training.steps", 10),
            ("training.warmup_steps", 1),
            ("eval_episodes", episodes.min(3)),
        ] {
            recipe::set(&mut table, key, Value::Integer(n));
        }
    }
    let resolved: DemoRecipe = recipe::resolve(table, config.zip(file_keys.as_ref()))?;
    resolved.training.validate()?;
    Ok(resolved)
}

/// Whether `--resume` continues the demo in `out`: false when it never got as far as writing
/// its recipe (it starts afresh); refused when the flags resolve to another recipe than the one
/// it ran with.
fn check_resumable(recipe: &DemoRecipe, out: &Path) -> anyhow::Result<bool> {
    let path = out.join(recipe::RECIPE_FILE);
    if !path.exists() {
        return Ok(false);
    }
    let previous = recipe::read_table(&path)?;
    let current = recipe::to_table(recipe)?;
    let differing = recipe::differing_recipe_keys(&previous, &current, &["provenance"]);
    if let Some(first) = differing.first() {
        anyhow::bail!(
            "--resume: the demo in {} ran with other values of {} (first: `{first}`); resume it \
             with the same flags, or give another --out",
            out.display(),
            differing.join(", ")
        );
    }
    Ok(true)
}

struct MethodResult {
    name: &'static str,
    train: Option<TrainOutcome>,
    success: f64,
    stderr: f64,
    /// Policies: success within the first chunk (Ta steps), from the first observation alone.
    /// None for the expert, which acts closed loop at every step.
    first_chunk: Option<f64>,
    /// Policies: the median |value| of each of the task's first-chunk aim metrics (empty for
    /// tasks that measure none).
    aim: std::collections::BTreeMap<&'static str, f64>,
    /// Policies: how many episodes reached each of the task's stages (None for the expert).
    stages: Option<String>,
    /// Policies: the evaluation, episode by episode (None for the expert).
    report: Option<sp_eval::EvalReport>,
}

pub fn run(args: DemoArgs, given: &Given) -> anyhow::Result<()> {
    let mut recipe = resolve(&args, given)?;
    let started = std::time::Instant::now();
    let out = &args.out;
    let resuming = args.resume && check_resumable(&recipe, out)?;
    if out.exists() && !resuming {
        std::fs::remove_dir_all(out).with_context(|| format!("clearing {}", out.display()))?;
    }
    std::fs::create_dir_all(out)?;
    let task = recipe.task_name();
    println!(
        "demo: task {task}, {} demonstrations, {} training steps per method, {} held-out episodes",
        recipe.episodes, recipe.training.steps, recipe.eval_episodes
    );

    let env_config = recipe.scene.env_config();
    let data_dir = out.join("data");
    let storage = sp_data::ImageStorage::Png;
    // A dataset appears whole or not at all (the writer renames it into place).
    let finished = (resuming && data_dir.exists())
        .then(|| Dataset::open(&data_dir))
        .transpose()?;
    let episodes = match finished {
        Some(dataset) => {
            println!(
                "demo: reusing {} ({} episodes)",
                data_dir.display(),
                dataset.episodes.len()
            );
            dataset.episodes.len()
        }
        None => {
            let collected = match recipe.aloha {
                Some(aloha) => {
                    let size = [recipe.scene.image_size[0], recipe.scene.image_size[1]];
                    let recording = crate::collect::AlohaRecording {
                        task: aloha,
                        size,
                        wrist: recipe.scene.wrist,
                        depth: None,
                    };
                    crate::collect::collect_aloha(recording, recipe.episodes, 0, 2, storage, &data_dir)?
                }
                None => crate::collect::collect(&env_config, recipe.episodes, 0, 2, storage, &data_dir)?,
            };
            println!(
                "collected {} episodes ({} frames) in {:.0} s",
                collected.episodes, collected.frames, collected.seconds
            );
            collected.episodes
        }
    };
    let provenance = Provenance::of_dataset(&data_dir)?;
    if let Some(recorded) = recipe.provenance.as_ref().and_then(|p| p.dataset_sha256.as_ref())
        && Some(recorded) != provenance.dataset_sha256.as_ref()
    {
        eprintln!(
            "note: the demonstrations differ from the ones the recipe recorded (fingerprint {recorded}); \
             rendering differs between machines and Mesa versions"
        );
    }
    recipe.provenance = Some(provenance);
    recipe::write(out, &recipe, "demo")?;
    let dataset = Dataset::open(&data_dir)?;

    let expert = match recipe.aloha {
        Some(aloha) => sp_eval::aloha::evaluate_aloha_expert(aloha, recipe.eval_episodes, recipe.eval_seed)?,
        None => evaluate_expert(&env_config, recipe.eval_episodes, recipe.eval_seed)?,
    };
    let mut results = vec![MethodResult {
        name: "expert (scripted, privileged state)",
        train: None,
        success: expert.success_rate,
        stderr: expert.stderr,
        first_chunk: None,
        aim: Default::default(),
        stages: expert.stages_reached(),
        report: None,
    }];
    for (variant, name) in METHODS {
        let dir = out.join(kebab_name(&variant));
        // On ALOHA, RGB-DP reads gym-aloha's `top` itself, as LeRobot's ALOHA policies do (and
        // with --wrist each gripper pair's left image).
        let cameras = match (recipe.aloha, variant) {
            (Some(_), EncoderVariant::Rgb) => AlohaViews::lerobot(recipe.scene.wrist).mapping(),
            _ => StereoMapping::default(),
        };
        let mapped;
        let dataset = match cameras.is_empty() {
            true => &dataset,
            false => {
                mapped = Dataset::open_mapped(&data_dir, &cameras)?;
                &mapped
            }
        };
        let mut method = TrainRecipe::preset(recipe.preset, variant, dataset)?;
        method.stereo = cameras;
        method.policy.training = recipe.training.clone();
        method.policy.scheduler.prediction_type = recipe.prediction;
        method.scene = recipe.scene.clone();
        method.run.workers = Some(method.workers());
        method.provenance = recipe.provenance.clone();
        method.policy.validate()?;
        // A method stopped mid-training left its state: continue it.
        let outcome = train(&method, dataset, &dir, resuming && dir.join("state").exists())?;
        println!(
            "{name}: trained {} steps in {:.0} s ({:.1} samples/s), loss {:.4}, validation {:.4}",
            outcome.steps,
            outcome.wall_secs,
            outcome.samples_per_sec,
            outcome.final_loss,
            outcome.validation_loss
        );
        let eval_args = EvalArgs {
            aloha: recipe.aloha,
            ..EvalArgs::local(
                &outcome.checkpoint,
                &recipe.scene,
                recipe.eval_episodes,
                recipe.eval_seed,
                dir.join("eval"),
            )
        };
        let report = eval(&eval_args, name)?;
        println!(
            "{name}: success {:.1}% +- {:.1}{}",
            100.0 * report.success_rate,
            100.0 * report.stderr,
            report
                .stages_reached()
                .map_or(String::new(), |s| format!(" (stages reached: {s})"))
        );
        // where the first chunk aims: a measure of the built-in tasks
        let aims = if recipe.aloha.is_some() {
            Vec::new()
        } else {
            let policy = crate::eval::load_for_inference(&outcome.checkpoint, None)?;
            first_chunk_aims(&policy, &env_config, recipe.eval_episodes, recipe.eval_seed)?
        };
        if !aims.is_empty() {
            std::fs::write(dir.join("eval/aim.json"), serde_json::to_string_pretty(&aims)?)?;
        }
        results.push(MethodResult {
            name,
            train: Some(outcome),
            success: report.success_rate,
            stderr: report.stderr,
            first_chunk: Some(report.success_within(sp_policy::DEFAULT_ACTION_STEPS)),
            aim: median_abs(&aims),
            stages: report.stages_reached(),
            report: Some(report),
        });
    }
    let wall = started.elapsed().as_secs_f64();
    let table = table(&task, episodes, &results);
    println!(
        "\n{table}\n{}\ntotal wall time {:.1} min; report in {}",
        headline(&recipe.task_name(), recipe.eval_episodes, &results),
        wall / 60.0,
        out.join("report.md").display()
    );
    write_report(&args, &recipe, &results, &table, wall)?;
    Ok(())
}

fn table(task: &str, demos: usize, results: &[MethodResult]) -> String {
    let mut t = String::from(
        "| task | demos | method | success | +- stderr | within the first chunk | first-chunk aim (median abs) | train time |\n|---|---|---|---|---|---|---|---|\n",
    );
    for r in results {
        let time = r
            .train
            .as_ref()
            .map_or("-".to_string(), |o| match o.resumed_from {
                0 => format!("{:.1} min", o.wall_secs / 60.0),
                step => format!("{:.1} min from step {step} (resumed)", o.wall_secs / 60.0),
            });
        let aim: Vec<String> = r.aim.iter().map(|(name, v)| format!("{name} {v:.2}")).collect();
        let _ = writeln!(
            t,
            "| {task} | {demos} | {} | {:.1}% | {:.1} | {} | {} | {time} |",
            r.name,
            100.0 * r.success,
            100.0 * r.stderr,
            r.first_chunk
                .map_or("-".to_string(), |f| format!("{:.1}%", 100.0 * f)),
            if aim.is_empty() {
                "-".to_string()
            } else {
                aim.join(", ")
            }
        );
    }
    t
}

/// The one sentence a reader takes away: each policy's success, and the stereo lead or deficit.
fn headline(task: &str, episodes: usize, results: &[MethodResult]) -> String {
    let policies: Vec<&MethodResult> = results.iter().filter(|r| r.train.is_some()).collect();
    let rates: Vec<String> = policies
        .iter()
        .map(|r| format!("{} {:.0}%", r.name, 100.0 * r.success))
        .collect();
    let lead = match policies.as_slice() {
        [stereo, rgb, ..] => {
            let points = 100.0 * (stereo.success - rgb.success);
            let lead = if points >= 0.5 {
                format!("; stereo leads by {points:.0} points")
            } else if points <= -0.5 {
                format!("; stereo trails by {:.0} points", -points)
            } else {
                "; level".to_string()
            };
            let paired = match (&stereo.report, &rgb.report) {
                (Some(a), Some(b)) => sp_eval::paired::PairedCounts::of(a, b).ok(),
                _ => None,
            };
            match paired {
                Some(k) => format!(
                    "{lead} (per seed: {} solved by both, {} by stereo alone, {} by RGB alone; exact McNemar p: {})",
                    k.both,
                    k.first_only,
                    k.second_only,
                    sp_eval::paired::format_p(k.mcnemar_p())
                ),
                None => lead,
            }
        }
        _ => String::new(),
    };
    format!(
        "{} on `{task}` ({episodes} held-out episodes each){lead}",
        rates.join(" vs ")
    )
}

/// success.png / .svg (a bar per method) and loss.png / .svg (each policy's training loss and its
/// final validation loss).
fn write_figures(
    out: &std::path::Path,
    task: &str,
    recipe: &DemoRecipe,
    results: &[MethodResult],
) -> anyhow::Result<()> {
    use crate::figure::{Bar, PALETTE, Series, method_colour};
    let colour = |r: &MethodResult| r.train.as_ref().map_or(PALETTE[0], |t| method_colour(t.variant));
    let bars: Vec<Bar> = results
        .iter()
        .map(|r| Bar {
            label: r.name.split(" (").next().unwrap_or(r.name).to_string(),
            rate: r.success,
            stderr: r.stderr,
            colour: colour(r),
            runs: Vec::new(),
        })
        .collect();
    crate::figure::success_bars(
        &out.join("success"),
        &format!("{task}: success on {} held-out seeds", recipe.eval_episodes),
        &bars,
    )?;
    let mut curves = Vec::new();
    for r in results {
        if let Some(t) = &r.train {
            curves.push(Series::binned_loss(
                format!("{} training", r.name),
                &t.losses,
                colour(r),
            ));
            let validation = Series::marker(
                format!("{} validation", r.name),
                t.steps,
                f64::from(t.validation_loss),
                colour(r),
            );
            curves.push(validation);
        }
    }
    crate::figure::log_curves(
        &out.join("loss"),
        &format!("{task}: training loss (mean per bin) and final validation loss"),
        "training step",
        "loss (MSE, log scale)",
        &curves,
    )
}

fn write_report(
    args: &DemoArgs,
    recipe: &DemoRecipe,
    results: &[MethodResult],
    table: &str,
    wall: f64,
) -> anyhow::Result<()> {
    let out = &args.out;
    let task = recipe.task_name();
    write_figures(out, &task, recipe, results)?;
    let mut md = format!(
        "# StereoPolicy demo: {task}\n\n**{}**\n\nRun: `stereopolicy demo --config recipe.toml` (this folder's resolved recipe; each method's \
         training recipe is `<method>/recipe.toml`), commit {}, on {}, {:.1} min in all{}. Both policies: {} presets, \
         AdamW lr {:e}, {} steps of batch {}, {} prediction, EMA, {} at evaluation, the same {} held-out seeds (offset {}, {}).\n\n{table}\n",
        headline(&task, recipe.eval_episodes, results),
        crate::recipe::COMMIT,
        sp_bench::machine::describe(),
        wall / 60.0,
        if args.resume {
            " (this invocation's, which continued an earlier one with --resume)"
        } else {
            ""
        },
        kebab_name(&recipe.preset),
        recipe.training.lr,
        recipe.training.steps,
        recipe.training.batch_size,
        kebab_name(&recipe.prediction),
        eval_sampler(),
        recipe.eval_episodes,
        recipe.eval_seed,
        sp_eval::seed_set_description(recipe.eval_seed),
    );
    if let Some(doc) = recipe
        .aloha
        .is_none()
        .then(|| recipe.scene.task.build().aim_metrics_doc())
        .flatten()
    {
        let _ = writeln!(
            md,
            "First-chunk aim: {doc}. Median over the held-out seeds; per seed in `<method>/eval/aim.json`.\n"
        );
    }
    md.push_str("![success rates with +- one standard error](success.png)\n\n");
    md.push_str("![training loss per method, validation loss at the end](loss.png)\n\n");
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
        if let Some(stages) = &r.stages {
            let _ = writeln!(
                md,
                "Stages reached (the furthest each episode got; a stage's failures are the drop from the one before): {stages}.\n"
            );
        }
    }
    std::fs::write(out.join("report.md"), md)?;
    Ok(())
}
