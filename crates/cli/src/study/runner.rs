//! The study runner every `study` command shares: one dataset, a list of runs (a method and a
//! training seed each) trained with one recipe and evaluated on the study seeds, each run's
//! result written as it finishes so that a stopped study continues with the runs it has not
//! finished (a run stopped mid-training resumes from its last checkpoint).
//!
//! Evaluation follows the paper: the success rate at several checkpoints of each run (its
//! `evals.jsonl`), best over checkpoints, and the final checkpoint on its own; both are
//! reported, the final one first (best-over-checkpoints picks on the seeds it reports).

use std::path::{Path, PathBuf};

use anyhow::Context;
use serde::{Deserialize, Serialize};
use sp_data::LeRobotDataset;
use sp_policy::encoder::EncoderVariant;
use sp_policy::{PolicyPreset, TrainingConfig};

use crate::args::{SceneArgs, kebab_name};
use crate::eval::{EvalArgs, eval};
use crate::train::{TrainRecipe, train};

/// What every run of a study shares.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StudyRecipe {
    /// Expert demonstrations in the study's dataset.
    pub demos: usize,
    /// Whether the dataset records depth (the depth and point-cloud methods read it).
    pub depth: bool,
    pub preset: PolicyPreset,
    pub training: TrainingConfig,
    pub scene: SceneArgs,
    /// Evaluation episodes per checkpoint.
    pub eval_episodes: usize,
    /// Their seed offset: [`sp_eval::STUDY_SEED_OFFSET`] unless told otherwise.
    pub eval_seed: u64,
    /// Checkpoints evaluated per run, evenly spaced, the last one final (1: the final only).
    pub checkpoints: usize,
}

/// One training run of a study.
#[derive(Debug, Clone, PartialEq)]
pub struct RunSpec {
    pub label: String,
    pub variant: EncoderVariant,
    pub seed: u64,
}

impl RunSpec {
    /// `runs/<variant>/seed-<s>` under the study's folder.
    pub fn dir(&self, study: &Path) -> PathBuf {
        study
            .join("runs")
            .join(kebab_name(&self.variant))
            .join(format!("seed-{}", self.seed))
    }
}

/// One checkpoint's evaluation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CheckpointEval {
    pub step: usize,
    pub success_rate: f64,
    pub stderr: f64,
}

/// What a finished run gives (`result.json` in its folder).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunResult {
    pub label: String,
    pub variant: EncoderVariant,
    pub seed: u64,
    /// The final checkpoint on the study seeds.
    pub last: CheckpointEval,
    /// Every evaluated checkpoint in step order (the final one last).
    pub checkpoints: Vec<CheckpointEval>,
    pub train_secs: f64,
    pub samples_per_sec: f64,
    pub final_loss: f32,
    pub validation_loss: f32,
    pub eval_secs: f64,
}

impl RunResult {
    /// The paper's protocol: the best checkpoint's success.
    pub fn best(&self) -> f64 {
        self.checkpoints
            .iter()
            .map(|c| c.success_rate)
            .fold(self.last.success_rate, f64::max)
    }
}

const RESULT_FILE: &str = "result.json";

/// Where a study keeps the recipe its runs share.
const STUDY_RECIPE_FILE: &str = "study.toml";

/// Starts the study in `out`, or continues the one there: refused when an earlier invocation
/// ran it with another recipe (its finished runs would be mixed with runs of this one).
pub fn begin(recipe: &StudyRecipe, out: &Path, command: &str) -> anyhow::Result<()> {
    std::fs::create_dir_all(out)?;
    let path = out.join(STUDY_RECIPE_FILE);
    if !path.exists() {
        let text = format!(
            "# The recipe every run of this study shares, written by `stereopolicy {command}` at commit {}.\n\
             # Running the same command with the same flags and --out continues the study.\n\n{}",
            crate::recipe::COMMIT,
            toml::to_string_pretty(recipe)?
        );
        sp_io::write_bytes_atomically(&path, text.as_bytes())?;
        return Ok(());
    }
    // Read back through the recipe type, so that fields added since (with their defaults)
    // compare as what the earlier runs used.
    let previous: StudyRecipe = toml::from_str(&std::fs::read_to_string(&path)?)
        .with_context(|| format!("reading {}", path.display()))?;
    let previous = crate::recipe::to_table(&previous)?;
    let current = crate::recipe::to_table(recipe)?;
    let keys: Vec<&str> = current.keys().map(String::as_str).collect();
    let differing = crate::recipe::differing_keys(&previous, &current, &keys);
    if let Some(first) = differing.first() {
        anyhow::bail!(
            "the study in {} ran with other values of {} (first: `{first}`); continue it with the \
             same flags, or give another --out",
            out.display(),
            differing.join(", ")
        );
    }
    Ok(())
}

/// The study's dataset in `<out>/data`: recorded unless a complete one is there (the writer
/// commits a dataset atomically, so one that opens with the asked-for episode count is whole).
pub fn dataset(recipe: &StudyRecipe, out: &Path) -> anyhow::Result<LeRobotDataset> {
    let dir = out.join("data");
    if let Ok(dataset) = LeRobotDataset::open(&dir, None) {
        let has_depth = !dataset.spec.depth_cameras.is_empty();
        if dataset.episodes.len() == recipe.demos && has_depth == recipe.depth {
            println!("study: reusing {} ({} episodes)", dir.display(), recipe.demos);
            return Ok(dataset);
        }
        anyhow::bail!(
            "{} holds {} episodes (depth: {has_depth}); this study records {} (depth: {}): \
             give another --out or remove it",
            dir.display(),
            dataset.episodes.len(),
            recipe.demos,
            recipe.depth
        );
    }
    let env = sp_sim::EnvConfig {
        depth: recipe.depth,
        ..recipe.scene.env_config()
    };
    let collected = crate::collect::collect(&env, recipe.demos, 0, 2, &dir)?;
    println!(
        "study: collected {} episodes ({} frames) in {:.0} s",
        collected.episodes, collected.frames, collected.seconds
    );
    Ok(LeRobotDataset::open(&dir, None)?)
}

/// Runs `spec` (or reads its result when it finished before).
pub fn run(
    recipe: &StudyRecipe,
    dataset: &LeRobotDataset,
    spec: &RunSpec,
    out: &Path,
) -> anyhow::Result<RunResult> {
    let dir = spec.dir(out);
    let result_path = dir.join(RESULT_FILE);
    if let Ok(text) = std::fs::read_to_string(&result_path) {
        let result: RunResult =
            serde_json::from_str(&text).with_context(|| format!("reading {}", result_path.display()))?;
        println!("study: {} seed {} done before, skipped", spec.label, spec.seed);
        return Ok(result);
    }
    let mut method = TrainRecipe::preset(recipe.preset, spec.variant, dataset)?;
    method.policy.training = recipe.training.clone();
    method.scene = recipe.scene.clone();
    method.run.seed = spec.seed;
    method.run.workers = Some(method.workers());
    method.run.eval_episodes = recipe.eval_episodes;
    method.run.eval_seed = recipe.eval_seed;
    // The final checkpoint is evaluated below (with its rollout sheet); the hook takes the
    // earlier ones.
    method.run.eval_every = match recipe.checkpoints {
        0 | 1 => 0,
        k => recipe.training.steps.div_ceil(k),
    };
    method.provenance = Some(crate::recipe::Provenance::of_dataset(&dataset.root)?);
    method.policy.validate()?;
    // A run stopped mid-training left its state: resume it.
    let resume = dir.join("state").exists();
    let outcome = train(&method, dataset, &dir, resume)?;
    let eval_args = EvalArgs::local(
        &outcome.checkpoint,
        &recipe.scene,
        recipe.eval_episodes,
        recipe.eval_seed,
        dir.join("eval"),
    );
    let report = eval(&eval_args, &spec.label)?;
    let last = CheckpointEval {
        step: outcome.steps,
        success_rate: report.success_rate,
        stderr: report.stderr,
    };
    let mut checkpoints: Vec<CheckpointEval> = crate::periodic_eval::rows(&dir)?
        .into_iter()
        .filter(|c| c.step < outcome.steps)
        .collect();
    checkpoints.push(last);
    let result = RunResult {
        label: spec.label.clone(),
        variant: spec.variant,
        seed: spec.seed,
        last,
        checkpoints,
        train_secs: outcome.wall_secs,
        samples_per_sec: outcome.samples_per_sec,
        final_loss: outcome.final_loss,
        validation_loss: outcome.validation_loss,
        eval_secs: report.wall_secs,
    };
    sp_io::write_bytes_atomically(&result_path, serde_json::to_string_pretty(&result)?.as_bytes())?;
    println!(
        "study: {} seed {}: success {:.0}% +- {:.0} (best over {} checkpoints {:.0}%), trained in {:.0} s",
        spec.label,
        spec.seed,
        100.0 * last.success_rate,
        100.0 * last.stderr,
        result.checkpoints.len(),
        100.0 * result.best(),
        outcome.wall_secs
    );
    Ok(result)
}

/// Mean and sample standard deviation (0 for one value).
pub fn mean_and_spread(values: &[f64]) -> (f64, f64) {
    let n = values.len().max(1) as f64;
    let mean = values.iter().sum::<f64>() / n;
    let spread = if values.len() > 1 {
        (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt()
    } else {
        0.0
    };
    (mean, spread)
}
