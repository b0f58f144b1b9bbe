//! The study runner every `study` command shares: a list of runs (a method, a training seed, the
//! scene and demonstration count its dataset is recorded with, and recipe overrides for
//! ablations) trained with one recipe and evaluated on the study seeds in their own scene, each
//! run's result written as it finishes so that a stopped study continues with the runs it has
//! not finished (a run stopped mid-training resumes from its last checkpoint). Runs that share a
//! scene and demonstration count share a dataset.
//!
//! Evaluation follows the paper: the success rate at several checkpoints of each run (its
//! `evals.jsonl`), best over checkpoints, and the final checkpoint on its own; both are
//! reported, the final one first (best-over-checkpoints picks on the seeds it reports).

use std::path::{Path, PathBuf};

use anyhow::Context;
use serde::{Deserialize, Serialize};
use sp_data::Dataset;
use sp_policy::encoder::{Backbone, EncoderVariant, VitRole, use_pretrained};
use sp_policy::{PolicyPreset, TrainingConfig};
use sp_sim::aloha::AlohaTask;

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
    /// One of LeRobot's ALOHA tasks in place of `scene.task`: gym-aloha's scene, cameras and
    /// scripted expert; of `scene`, only the image size applies.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub aloha: Option<AlohaTask>,
}

impl StudyRecipe {
    /// The task's name in reports: `reach`, `aloha-insertion`.
    pub fn task_name(&self) -> &'static str {
        match self.aloha {
            Some(task) => task.name(),
            None => self.scene.task.name(),
        }
    }

    /// The flag that names the task on the command line: `--task reach`, `--aloha insertion`.
    pub fn task_flag(&self) -> String {
        match self.aloha {
            Some(task) => format!("--aloha {}", crate::args::kebab_name(&task)),
            None => format!("--task {}", self.scene.task.name()),
        }
    }
}

/// One training run of a study.
#[derive(Debug, Clone, PartialEq)]
pub struct RunSpec {
    /// The method's name in tables.
    pub label: String,
    /// What the study varies for this run (`baseline 6 cm, distance 0.8 m`); empty when only
    /// the method does.
    pub condition: String,
    pub variant: EncoderVariant,
    pub seed: u64,
    /// The run's folder under `<study>/runs`.
    pub name: PathBuf,
    /// The scene its dataset is recorded in and it is evaluated in.
    pub scene: SceneArgs,
    pub demos: usize,
    /// Dotted recipe keys set on the run's training recipe (`policy.encoder.transformer.readout`):
    /// ablations.
    pub overrides: Vec<(String, toml::Value)>,
    /// A pretrained network the run starts from (`train --backbone --vit-role`): the backbone
    /// study.
    pub pretrained: Option<(Backbone, PathBuf, VitRole)>,
}

impl RunSpec {
    /// `variant` on the study's own scene and demonstrations, in `runs/<variant>/seed-<s>`.
    pub fn method(recipe: &StudyRecipe, label: &str, variant: EncoderVariant, seed: u64) -> Self {
        Self {
            label: label.to_string(),
            condition: String::new(),
            variant,
            seed,
            name: PathBuf::from(kebab_name(&variant)).join(format!("seed-{seed}")),
            scene: recipe.scene.clone(),
            demos: recipe.demos,
            overrides: Vec::new(),
            pretrained: None,
        }
    }

    /// This run under condition `condition`, in `runs/<folder>/<variant>/seed-<s>`.
    pub fn under(mut self, condition: &str, folder: &str) -> Self {
        self.condition = condition.to_string();
        self.name = PathBuf::from(folder).join(&self.name);
        self
    }

    /// This run with training seed `seed` (its folder's last part `seed-<s>`).
    pub fn with_seed(&self, seed: u64) -> Self {
        Self {
            seed,
            name: self.name.with_file_name(format!("seed-{seed}")),
            ..self.clone()
        }
    }

    pub fn dir(&self, study: &Path) -> PathBuf {
        study.join("runs").join(&self.name)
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
    #[serde(default)]
    pub condition: String,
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
    /// The final checkpoint's episodes (its `eval/results.json`, read back with the result;
    /// empty where that file is missing).
    #[serde(skip)]
    pub episodes: Vec<sp_eval::EpisodeResult>,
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
    let differing = crate::recipe::differing_recipe_keys(&previous, &current, &[]);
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

/// Where the dataset of `spec`'s scene and demonstrations lives: `<out>/data` for the study's
/// own, `<out>/datasets/<scene, demos>` for the others.
fn dataset_dir(recipe: &StudyRecipe, spec: &RunSpec, out: &Path) -> PathBuf {
    if spec.scene == recipe.scene && spec.demos == recipe.demos {
        return out.join("data");
    }
    let s = &spec.scene;
    let mut name = format!(
        "{}-{}-b{:.3}-d{:.2}{}-{}x{}-{}demos",
        recipe.task_name(),
        s.angle.name(),
        s.baseline_m,
        s.distance_m,
        if s.wrist { "-wrist" } else { "" },
        s.image_size[0],
        s.image_size[1],
        spec.demos
    );
    // Depth and materials change what is recorded too.
    if s.depth_model != sp_sim::depth_sensor::DepthModel::Perfect {
        name.push_str(&format!("-{}-depth", s.depth_model));
    }
    if s.object_material != sp_sim::material::ObjectMaterial::Default {
        name.push_str(&format!("-{}", s.object_material));
    }
    out.join("datasets").join(name)
}

/// The dataset of `spec` (its scene and demonstrations): recorded unless a complete one is
/// there (the writer commits a dataset atomically, so one that opens with the asked-for episode
/// count is whole).
fn dataset(recipe: &StudyRecipe, spec: &RunSpec, out: &Path) -> anyhow::Result<Dataset> {
    let dir = dataset_dir(recipe, spec, out);
    if let Ok(dataset) = Dataset::open(&dir) {
        let has_depth = !dataset.spec.depth_cameras.is_empty();
        if dataset.episodes.len() == spec.demos && has_depth == recipe.depth {
            println!("study: reusing {} ({} episodes)", dir.display(), spec.demos);
            return Ok(dataset);
        }
        anyhow::bail!(
            "{} holds {} episodes (depth: {has_depth}); this study records {} (depth: {}): \
             give another --out or remove it",
            dir.display(),
            dataset.episodes.len(),
            spec.demos,
            recipe.depth
        );
    }
    let storage = sp_data::ImageStorage::Png;
    let collected = match recipe.aloha {
        Some(task) => {
            let size = [spec.scene.image_size[0], spec.scene.image_size[1]];
            let depth = recipe.depth.then_some(spec.scene.depth_model);
            let recording = crate::collect::AlohaRecording {
                task,
                size,
                wrist: spec.scene.wrist,
                depth,
            };
            crate::collect::collect_aloha(recording, spec.demos, 0, 2, storage, &dir)?
        }
        None => {
            let env = sp_sim::EnvConfig {
                depth: recipe.depth,
                ..spec.scene.env_config()
            };
            crate::collect::collect(&env, spec.demos, 0, 2, storage, &dir)?
        }
    };
    println!(
        "study: collected {} episodes ({} frames) in {:.0} s",
        collected.episodes, collected.frames, collected.seconds
    );
    Ok(Dataset::open(&dir)?)
}

/// Every run of `specs` in order (or its result when it finished before), each dataset opened
/// once for the consecutive runs that share it.
pub fn run_all(recipe: &StudyRecipe, specs: &[RunSpec], out: &Path) -> anyhow::Result<Vec<RunResult>> {
    let mut open: Option<(PathBuf, Dataset)> = None;
    let mut results = Vec::new();
    for spec in specs {
        if let Some(mut result) = finished(spec, out)? {
            // A run finished under an older layout of the study keeps its numbers, and is
            // reported under this study's condition.
            result.condition = spec.condition.clone();
            println!(
                "study: {} {} seed {} done before, skipped",
                spec.label, spec.condition, spec.seed
            );
            results.push(result);
            continue;
        }
        let dir = dataset_dir(recipe, spec, out);
        if open.as_ref().is_none_or(|(d, _)| *d != dir) {
            drop(open.take()); // one dataset in memory at a time
            open = Some((dir, dataset(recipe, spec, out)?));
        }
        let (_, data) = open.as_ref().unwrap_or_else(|| unreachable!("opened above"));
        results.push(run(recipe, data, spec, out)?);
    }
    Ok(results)
}

/// The result of `spec` when it finished in an earlier invocation.
fn finished(spec: &RunSpec, out: &Path) -> anyhow::Result<Option<RunResult>> {
    let path = spec.dir(out).join(RESULT_FILE);
    let Ok(text) = std::fs::read_to_string(&path) else {
        return Ok(None);
    };
    let mut result: RunResult =
        serde_json::from_str(&text).with_context(|| format!("reading {}", path.display()))?;
    let episodes = spec.dir(out).join("eval/results.json");
    if let Ok(text) = std::fs::read_to_string(&episodes) {
        let report: sp_eval::EvalReport =
            serde_json::from_str(&text).with_context(|| format!("reading {}", episodes.display()))?;
        result.episodes = report.episodes;
    }
    Ok(Some(result))
}

/// Trains and evaluates `spec` on `dataset`.
fn run(recipe: &StudyRecipe, dataset: &Dataset, spec: &RunSpec, out: &Path) -> anyhow::Result<RunResult> {
    let dir = spec.dir(out);
    let result_path = dir.join(RESULT_FILE);
    let mut method = TrainRecipe::preset(recipe.preset, spec.variant, dataset)?;
    method.policy.training = recipe.training.clone();
    method.scene = spec.scene.clone();
    if !spec.overrides.is_empty() {
        let mut table = crate::recipe::to_table(&method)?;
        for (key, value) in &spec.overrides {
            crate::recipe::set(&mut table, key, value.clone());
        }
        method = toml::Value::Table(table).try_into().with_context(|| {
            format!(
                "the overrides {:?} of run {}",
                spec.overrides,
                spec.name.display()
            )
        })?;
    }
    if let Some((backbone, file, role)) = &spec.pretrained {
        use_pretrained(&mut method.policy.encoder, *backbone, file, *role)?;
    }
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
    let eval_args = EvalArgs {
        aloha: recipe.aloha,
        ..EvalArgs::local(
            &outcome.checkpoint,
            &spec.scene,
            recipe.eval_episodes,
            recipe.eval_seed,
            dir.join("eval"),
        )
    };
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
        condition: spec.condition.clone(),
        variant: spec.variant,
        seed: spec.seed,
        last,
        checkpoints,
        train_secs: outcome.wall_secs,
        samples_per_sec: outcome.samples_per_sec,
        final_loss: outcome.final_loss,
        validation_loss: outcome.validation_loss,
        eval_secs: report.wall_secs,
        episodes: report.episodes.clone(),
    };
    sp_io::write_bytes_atomically(&result_path, serde_json::to_string_pretty(&result)?.as_bytes())?;
    println!(
        "study: {} {} seed {}: success {:.0}% +- {:.0} (best over {} checkpoints {:.0}%), trained in {:.0} s",
        spec.label,
        spec.condition,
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
