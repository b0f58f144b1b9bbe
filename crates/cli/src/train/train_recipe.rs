//! The recipe of a training run: what `train --config` reads and every run writes as
//! `recipe.toml` ([`crate::recipe`] holds the file machinery), resolved from the preset, the
//! file and the flags, and validated against its dataset.

use std::path::PathBuf;

use anyhow::{Context, bail};
use serde::{Deserialize, Serialize};
use sp_data::LeRobotDataset;
use sp_policy::encoder::EncoderVariant;
use sp_policy::{DataShape, PolicyConfig, PolicyPreset};
use toml::{Table, Value};

use super::TrainArgs;
use crate::args::{SceneArgs, kebab};
use crate::recipe::{self, Given, Provenance, RECIPE_FILE};

/// How this run is carried out (the policy's config holds what is learned and how).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunSettings {
    pub seed: u64,
    /// Data-parallel workers; None until resolved (then this machine's default).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub workers: Option<usize>,
    pub checkpoint_every: usize,
    pub eval_every: usize,
    pub eval_episodes: usize,
}

impl Default for RunSettings {
    fn default() -> Self {
        Self {
            seed: 0,
            workers: None,
            checkpoint_every: 100,
            eval_every: 0,
            eval_episodes: 20,
        }
    }
}

/// Everything a training run is: what `--config` reads and `recipe.toml` holds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainRecipe {
    pub dataset: PathBuf,
    /// The whole-policy preset `policy` started from.
    pub preset: PolicyPreset,
    pub run: RunSettings,
    pub policy: PolicyConfig,
    /// The benchmark scene of periodic evaluations.
    pub scene: SceneArgs,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub provenance: Option<Provenance>,
}

impl TrainRecipe {
    /// Data-parallel workers of this run.
    pub fn workers(&self) -> usize {
        self.run
            .workers
            .unwrap_or_else(|| default_workers(self.policy.training.batch_size))
    }

    /// The preset's recipe for `dataset` with encoder `variant`.
    pub fn preset(
        preset: PolicyPreset,
        variant: EncoderVariant,
        dataset: &LeRobotDataset,
    ) -> anyhow::Result<Self> {
        Ok(Self {
            dataset: dataset.root.clone(),
            preset,
            run: RunSettings::default(),
            policy: PolicyConfig::preset(preset, variant, data_shape(dataset)?),
            scene: SceneArgs::default(),
            provenance: None,
        })
    }
}

/// What the dataset gives a policy: its stereo views, image size, state and action widths.
pub fn data_shape(dataset: &LeRobotDataset) -> anyhow::Result<DataShape> {
    let image_size = dataset
        .spec
        .cameras
        .first()
        .with_context(|| format!("{}: the dataset has no cameras", dataset.root.display()))?
        .size;
    Ok(DataShape {
        views: dataset.stereo_views().len(),
        image_size,
        state_dim: dataset.spec.state_names.len(),
        action_dim: dataset.spec.action_names.len(),
    })
}

/// One worker per core, each with at least 4 samples of the batch: on a many-core machine
/// shards of one or two samples would leave each GEMM a handful of rows.
pub fn default_workers(batch_size: usize) -> usize {
    let cores = std::thread::available_parallelism().map_or(1, usize::from);
    cores.clamp(1, (batch_size / 4).max(1))
}

/// The flags of `train` that set a recipe key, by clap id.
const FLAG_KEYS: [(&str, &str); 10] = [
    ("steps", "policy.training.steps"),
    ("batch_size", "policy.training.batch_size"),
    ("lr", "policy.training.lr"),
    ("warmup_steps", "policy.training.warmup_steps"),
    ("prediction", "policy.scheduler.prediction_type"),
    ("seed", "run.seed"),
    ("workers", "run.workers"),
    ("checkpoint_every", "run.checkpoint_every"),
    ("eval_every", "run.eval_every"),
    ("eval_episodes", "run.eval_episodes"),
];

/// The recipe of `args` (preset, then the recipe file, then the flags in `given`), validated
/// against its dataset, which is returned opened.
pub fn resolve(args: &TrainArgs, given: &Given) -> anyhow::Result<(TrainRecipe, LeRobotDataset)> {
    let config = args.config.clone().or_else(|| {
        args.resume
            .then(|| args.out.join(RECIPE_FILE))
            .filter(|p| p.exists())
    });
    let file = config.as_deref().map(recipe::read_table).transpose()?;
    let file_str = |key: &str| {
        file.as_ref()
            .and_then(|f| recipe::get(f, key))
            .and_then(Value::as_str)
            .map(str::to_string)
    };
    let dataset_path = match (&args.dataset, file_str("dataset")) {
        (Some(path), _) => path.clone(),
        (None, Some(path)) => PathBuf::from(path),
        (None, None) => bail!("give --dataset (or a recipe with `dataset`)"),
    };
    let dataset = LeRobotDataset::open(&dataset_path, None)?;
    let preset = match (args.preset, file_str("preset")) {
        (Some(p), _) => p,
        (None, Some(name)) => kebab(&name).map_err(|e| anyhow::anyhow!("recipe key `preset`: {e}"))?,
        (None, None) => PolicyPreset::CpuSmall,
    };
    let variant = match (args.variant, file_str("policy.encoder.variant")) {
        (Some(v), _) => v,
        (None, Some(name)) => {
            kebab(&name).map_err(|e| anyhow::anyhow!("recipe key `policy.encoder.variant`: {e}"))?
        }
        (None, None) => EncoderVariant::Stereo,
    };
    let mut table = match recipe::to_value(&TrainRecipe::preset(preset, variant, &dataset)?)? {
        Value::Table(t) => t,
        _ => Table::new(),
    };
    let mut file_keys = file.clone();
    if let Some(f) = file_keys.as_mut() {
        // A preset or encoder chosen on the command line replaces the file's own.
        if args.preset.is_some() {
            recipe::remove(f, "policy");
        } else if args.variant.is_some() {
            recipe::remove(f, "policy.encoder");
        }
        recipe::remove(f, "dataset");
        recipe::merge(&mut table, f.clone());
    }
    recipe::set(&mut table, "dataset", recipe::to_value(&dataset_path)?);
    let flags = recipe::to_value(args)?;
    for (id, key) in FLAG_KEYS {
        if let Some(value) = flags.get(id) {
            recipe::set(&mut table, key, value.clone());
        }
    }
    if let Value::Table(scene) = recipe::to_value(&args.scene)? {
        for (id, value) in scene.into_iter().filter(|(id, _)| given.contains(id)) {
            recipe::set(&mut table, &format!("scene.{id}"), value);
        }
    }
    let mut resolved: TrainRecipe = recipe::resolve(table, config.as_deref().zip(file_keys.as_ref()))?;
    resolved.run.workers = Some(resolved.workers());
    resolved.policy.validate()?;
    let expected = data_shape(&dataset)?;
    let shape = resolved.policy.data_shape();
    if resolved.policy.variant() != EncoderVariant::StateOnly && shape != expected
        || (shape.state_dim, shape.action_dim) != (expected.state_dim, expected.action_dim)
    {
        bail!(
            "invalid config: the policy reads {shape:?} but {} gives {expected:?}",
            dataset.root.display()
        );
    }
    let current = Provenance::of_dataset(&dataset.root)?;
    if let Some(path) = &config {
        Provenance::check(resolved.provenance.as_ref(), &current, path, &dataset.root)?;
    }
    resolved.provenance = Some(current);
    Ok((resolved, dataset))
}
