//! The recipe of a training run: what `train --config` reads and every run writes as
//! `recipe.toml` ([`crate::recipe`] holds the file machinery), resolved from the preset, the
//! file and the flags, and validated against its dataset.

use std::path::PathBuf;

use super::TrainArgs;
use crate::args::SceneArgs;
use crate::recipe::{self, Given, Provenance, RECIPE_FILE};
use crate::scene_record;
use anyhow::{Context, bail};
use serde::{Deserialize, Serialize};
use sp_data::{Dataset, StereoMapping};
use sp_policy::encoder::ViewCamera;
use sp_policy::encoder::{EncoderVariant, freeze_backbone, use_pretrained};
use sp_policy::{DataShape, PolicyConfig, PolicyPreset};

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
    /// Seed offset of the periodic evaluations: 0, the development seeds, unless a study
    /// evaluates on its own.
    #[serde(default)]
    pub eval_seed: u64,
}

impl Default for RunSettings {
    fn default() -> Self {
        Self {
            seed: 0,
            workers: None,
            checkpoint_every: 100,
            eval_every: 0,
            eval_episodes: 20,
            eval_seed: 0,
        }
    }
}

/// Everything a training run is: what `--config` reads and `recipe.toml` holds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainRecipe {
    pub dataset: PathBuf,
    /// Stereo pairs of a dataset not written in our key convention (`[stereo.<view>]`; see
    /// sp_data::stereo_mapping); empty for datasets `collect` wrote.
    #[serde(default, skip_serializing_if = "StereoMapping::is_empty")]
    pub stereo: StereoMapping,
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
    pub fn preset(preset: PolicyPreset, variant: EncoderVariant, dataset: &Dataset) -> anyhow::Result<Self> {
        let mut policy = PolicyConfig::preset(preset, variant, data_shape(dataset)?);
        if let Some(cameras) = policy.encoder.world_cameras_mut() {
            *cameras = world_cameras(dataset);
        }
        // The presets crop clouds to the benchmark's workspace; ALOHA's table is elsewhere.
        if dataset.spec.robot_type == sp_sim::aloha::ROBOT_TYPE
            && let Some(bounds) = policy.encoder.cloud_bounds_mut()
        {
            *bounds = sp_sim::aloha::WORKSPACE;
        }
        Ok(Self {
            dataset: dataset.root.clone(),
            stereo: StereoMapping::default(),
            preset,
            run: RunSettings::default(),
            policy,
            scene: SceneArgs::default(),
            provenance: None,
        })
    }
}

/// The dataset's depth cameras that are calibrated in the world (fixed cameras), by view
/// index: what the point-cloud and RGBD-3DDA encoders lift depth with.
pub fn world_cameras(dataset: &Dataset) -> Vec<ViewCamera> {
    let views = dataset.stereo_views();
    dataset
        .spec
        .depth_cameras
        .iter()
        .filter_map(|c| {
            let calibration = c.calibration.as_ref()?;
            Some(ViewCamera {
                view: views.iter().position(|v| *v == calibration.view)?,
                camera: calibration.pinhole()?,
            })
        })
        .collect()
}

/// What the dataset gives a policy: its stereo views, image size, state and action widths.
pub fn data_shape(dataset: &Dataset) -> anyhow::Result<DataShape> {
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

/// The recipe of `args` (preset, then the recipe file, then the flags in `given`), validated
/// against its dataset, which is returned opened.
pub fn resolve(args: &TrainArgs, given: &Given) -> anyhow::Result<(TrainRecipe, Dataset)> {
    let config = args.training.config.clone().or_else(|| {
        args.resume
            .then(|| args.out.join(RECIPE_FILE))
            .filter(|p| p.exists())
    });
    let file = config.as_deref().map(recipe::read_table).transpose()?;
    let dataset_path = match (
        &args.dataset,
        recipe::choice::<PathBuf>(file.as_ref(), "dataset")?,
    ) {
        (Some(path), _) => path.clone(),
        (None, Some(path)) => path,
        (None, None) => bail!("give --dataset (or a recipe with `dataset`)"),
    };
    // Flags name the pairs in place of the file's `[stereo]` table.
    let stereo = if args.stereo.is_empty() {
        match file.as_ref().and_then(|f| recipe::get(f, "stereo")) {
            Some(table) => table
                .clone()
                .try_into::<StereoMapping>()
                .context("recipe key `stereo`")?,
            None => StereoMapping::default(),
        }
    } else {
        StereoMapping::from_flags(&args.stereo).map_err(anyhow::Error::msg)?
    };
    let dataset = Dataset::open_mapped(&dataset_path, &stereo)?;
    for camera in &dataset.spec.cameras {
        if camera.calibration.is_none() && sp_data::lerobot::keys::stereo_view(&camera.key).is_some() {
            eprintln!(
                "note: stereo camera `{}` is uncalibrated (no info.stereo in the dataset, no baseline_m and intrinsics given): \
                 image methods run, methods that lift depth with the rig's geometry cannot",
                camera.key
            );
        }
    }
    let preset = args.training.preset(file.as_ref())?;
    let variant = args
        .variant
        .or(recipe::choice(file.as_ref(), "policy.encoder.variant")?)
        .unwrap_or(EncoderVariant::Stereo);
    if variant.reads_depth() && !stereo.is_empty() {
        bail!(
            "the `{}` encoder reads depth, and a stereo mapping ({:?}) reads RGB cameras only: \
             depth methods train on the dataset's own `observation.depth.<view>_left` without `--stereo` / `[stereo]`",
            crate::args::kebab_name(&variant),
            stereo.source_keys().unwrap_or_default()
        );
    }
    let mut table = recipe::to_table(&TrainRecipe::preset(preset, variant, &dataset)?)?;
    // The scene the data was recorded in, unless the file or a flag names another.
    if let Some(recorded) = scene_record::read(&dataset.root.join(scene_record::DATASET_FILE))? {
        recipe::set(&mut table, "scene", recipe::to_value(&recorded)?);
    }
    let mut file_keys = file.clone();
    if let Some(f) = file_keys.as_mut() {
        // A preset or encoder chosen on the command line replaces the file's own.
        if args.training.preset.is_some() {
            recipe::replace_by_flag(f, "policy", "--preset");
        } else if args.variant.is_some() {
            recipe::replace_by_flag(f, "policy.encoder", "--variant");
        }
        recipe::remove(f, "dataset");
        recipe::merge(&mut table, f.clone());
    }
    recipe::set(&mut table, "preset", recipe::to_value(&preset)?);
    recipe::set(&mut table, "dataset", recipe::to_value(&dataset_path)?);
    if !args.stereo.is_empty() {
        recipe::remove(&mut table, "stereo");
    }
    recipe::set(&mut table, "stereo", recipe::to_value(&stereo)?);
    args.training
        .apply(&mut table, "policy.training", "policy.scheduler.prediction_type")?;
    let run = [
        ("seed", recipe::to_value(&args.seed)?),
        ("workers", recipe::to_value(&args.workers)?),
        ("checkpoint_every", recipe::to_value(&args.checkpoint_every)?),
        ("eval_every", recipe::to_value(&args.eval_every)?),
        ("eval_episodes", recipe::to_value(&args.eval_episodes)?),
        ("eval_seed", recipe::to_value(&args.eval_seed)?),
    ];
    for (field, value) in run {
        recipe::set(&mut table, &format!("run.{field}"), value);
    }
    recipe::set_given_scene(&mut table, &args.scene, given)?;
    let mut resolved: TrainRecipe = recipe::resolve(table, config.as_deref().zip(file_keys.as_ref()))?;
    resolved.run.workers = Some(resolved.workers());
    if let (Some(backbone), Some(file)) = (args.backbone, &args.backbone_weights) {
        if backbone.vit().is_none() && args.vit_role.is_some() {
            bail!(
                "--vit-role is for a ViT --backbone; `{}` is a CNN",
                backbone.name()
            );
        }
        use_pretrained(
            &mut resolved.policy.encoder,
            backbone,
            file,
            args.vit_role.unwrap_or_default(),
        )?;
        if args.freeze_backbone {
            freeze_backbone(&mut resolved.policy.encoder)?;
        }
    }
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

/// The recipe keys a resumed run must share with the run it continues: everything that changes
/// what is learned (the checkpoint and evaluation intervals and the scene do not).
const RESUMED_KEYS: [&str; 6] = [
    "dataset",
    "stereo",
    "provenance.dataset_sha256",
    "policy",
    "run.seed",
    "run.workers",
];

/// Refuses to resume the run in `out` with a recipe that would not continue it, naming the
/// keys that differ, before anything in `out` is overwritten.
pub fn check_resumable(recipe: &TrainRecipe, out: &std::path::Path) -> anyhow::Result<()> {
    let path = out.join(RECIPE_FILE);
    if !path.exists() {
        return Ok(());
    }
    let previous = recipe::read_table(&path)?;
    let differing = recipe::differing_keys(&previous, &recipe::to_table(recipe)?, &RESUMED_KEYS);
    if let Some(first) = differing.first() {
        bail!(
            "--resume: the run in {} was trained with other values of {} (first: `{first}`); \
             resume it with its own recipe, or train into a new --out",
            out.display(),
            differing.join(", ")
        );
    }
    Ok(())
}
