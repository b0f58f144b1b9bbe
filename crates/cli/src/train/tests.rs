//! Recipes of `train`: the preset builds what it names, a recipe file and the flags override it
//! in that order, a run's `recipe.toml` reproduces it, and bad recipes are refused by name.

use std::path::{Path, PathBuf};

use burn::module::Module;
use clap::{CommandFactory, FromArgMatches};
use sp_data::lerobot::Side;
use sp_data::lerobot::keys::image_key;
use sp_data::{CameraSpec, DatasetSpec, Episode, Frame, Image, LeRobotWriter};
use sp_diffusion::{PredictionType, UnetArchitecture};
use sp_policy::PolicyPreset;

use super::{TrainArgs, TrainRecipe, resolve};
use crate::recipe::Given;

/// A fresh scratch folder for one test.
fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("sp-train-recipe-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// A one-view stereo dataset of 36x36 images with Ds `state_dim` and Da 10.
fn dataset(dir: &Path, state_dim: usize) -> PathBuf {
    let size = [36, 36];
    let camera = |side| CameraSpec {
        key: image_key("front", side),
        size,
        calibration: None,
        storage: Default::default(),
    };
    let names = |n: usize, p: &str| (0..n).map(|i| format!("{p}{i}")).collect();
    let spec = DatasetSpec {
        fps: 10,
        robot_type: "test".into(),
        cameras: vec![camera(Side::Left), camera(Side::Right)],
        depth_cameras: Vec::new(),
        state_names: names(state_dim, "s"),
        action_names: names(10, "a"),
    };
    let image = Image {
        width: size[1],
        height: size[0],
        rgb: vec![128; size[0] * size[1] * 3],
    };
    let frames = (0..4)
        .map(|t| Frame {
            images: vec![image.clone(), image.clone()],
            depths: Vec::new(),
            state: vec![t as f32; state_dim],
            action: vec![t as f32; 10],
            timestamp: t as f32 / 10.0,
        })
        .collect();
    let root = dir.join("data");
    let mut writer = LeRobotWriter::create(&root, spec).unwrap();
    writer
        .add_episode(&Episode {
            task: "test".into(),
            frames,
        })
        .unwrap();
    writer.finish().unwrap()
}

/// `train <flags>` as the command line gives it: the arguments and which were given.
fn parse(flags: &[&str]) -> (TrainArgs, Given) {
    let argv = std::iter::once("stereopolicy")
        .chain(std::iter::once("train"))
        .chain(flags.iter().copied());
    let matches = crate::Cli::command().try_get_matches_from(argv).unwrap();
    let given = Given::from_matches(matches.subcommand().unwrap().1);
    match crate::Cli::from_arg_matches(&matches).unwrap().command {
        crate::Command::Train(args) => (args, given),
        _ => unreachable!("parsed a train command"),
    }
}

fn resolved(flags: &[&str]) -> anyhow::Result<TrainRecipe> {
    let (args, given) = parse(flags);
    resolve(&args, &given).map(|(recipe, _)| recipe)
}

#[test]
fn train_preset_paper_builds_the_255m_parameter_unet() {
    let dir = scratch("paper");
    // Ds 9, Da 10, one view of 128-d features: G = 2 x (128 + 9) = 274, the reference setting.
    let data = dataset(&dir, 9);
    let recipe = resolved(&[
        "--preset",
        "paper",
        "--dataset",
        data.to_str().unwrap(),
        "--out",
        "x",
    ])
    .unwrap();
    assert_eq!(recipe.policy.unet, UnetArchitecture::paper());
    assert_eq!(recipe.policy.global_cond_dim(), 274);
    let unet = recipe
        .policy
        .unet_config()
        .init(&burn::prelude::Device::flex())
        .unwrap();
    assert_eq!(unet.num_params(), 255_612_042);
    assert_eq!(recipe.policy.training.lr, 1e-4);
    assert_eq!(recipe.policy.scheduler.prediction_type, PredictionType::Epsilon);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn flags_override_the_recipe_file_which_overrides_the_preset() {
    let dir = scratch("order");
    let data = dataset(&dir, 10);
    let file = dir.join("recipe.toml");
    let text = format!(
        "dataset = {:?}\n[run]\nseed = 7\n[policy.training]\nsteps = 30\nlr = 0.002\n[scene]\nbaseline_m = 0.1\n",
        data.display().to_string()
    );
    std::fs::write(&file, text).unwrap();
    let config = file.to_str().unwrap();
    let recipe = resolved(&["--config", config, "--lr", "0.005", "--out", "x"]).unwrap();
    let preset = sp_policy::TrainingConfig::cpu_small();
    assert_eq!(recipe.preset, PolicyPreset::CpuSmall);
    assert_eq!(recipe.policy.training.steps, 30, "the file's");
    assert_eq!(recipe.policy.training.lr, 0.005, "the flag's");
    assert_eq!(
        recipe.policy.training.batch_size, preset.batch_size,
        "the preset's"
    );
    assert_eq!(recipe.run.seed, 7);
    assert_eq!(
        recipe.scene.baseline_m, 0.1,
        "a scene flag left at its default keeps the file's"
    );
    let recipe = resolved(&["--config", config, "--baseline-m", "0.04", "--out", "x"]).unwrap();
    assert_eq!(
        recipe.scene.baseline_m, 0.04,
        "a scene flag given overrides the file"
    );
    // A preset given on the command line wins over the file's, and is recorded as such.
    let text = std::fs::read_to_string(&file).unwrap();
    std::fs::write(&file, format!("preset = \"cpu-small\"\n{text}")).unwrap();
    let recipe = resolved(&["--config", config, "--preset", "real", "--out", "x"]).unwrap();
    assert_eq!(recipe.preset, PolicyPreset::Real);
    assert_eq!(recipe.policy.unet, UnetArchitecture::real());
    assert_eq!(recipe.run.seed, 7, "the file's other tables still apply");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_written_recipe_resolves_to_itself_and_refuses_other_data() {
    let dir = scratch("roundtrip");
    let data = dataset(&dir, 10);
    let data_arg = data.to_str().unwrap();
    let first = resolved(&[
        "--dataset",
        data_arg,
        "--variant",
        "rgb",
        "--steps",
        "12",
        "--out",
        "x",
    ])
    .unwrap();
    let written = crate::recipe::write(&dir, &first, "train").unwrap();
    let again = resolved(&["--config", written.to_str().unwrap(), "--out", "y"]).unwrap();
    assert_eq!(again, first);
    // --resume without --config continues from the run folder's own recipe.
    let resumed = resolved(&["--resume", "--out", dir.to_str().unwrap()]).unwrap();
    assert_eq!(resumed, first);

    // Resuming that run with another step count is refused before its recipe is touched.
    let longer = resolved(&["--resume", "--steps", "13", "--out", dir.to_str().unwrap()]).unwrap();
    let err = super::check_resumable(&longer, &dir).unwrap_err().to_string();
    assert!(err.contains("policy.training.steps"), "{err}");
    super::check_resumable(&first, &dir).unwrap();
    // ... and with the same settings on other data under the same path.
    let mut other_data = first.clone();
    if let Some(p) = other_data.provenance.as_mut() {
        p.dataset_sha256 = Some("0".repeat(64));
    }
    let err = super::check_resumable(&other_data, &dir).unwrap_err().to_string();
    assert!(err.contains("dataset_sha256"), "{err}");

    // Other data under the same path: the recorded fingerprint no longer matches.
    let frames = data.join("meta/info.json");
    let info = std::fs::read_to_string(&frames).unwrap();
    std::fs::write(&frames, info.replace("\"fps\": 10", "\"fps\": 10 ")).unwrap();
    let err = resolved(&["--config", written.to_str().unwrap(), "--out", "y"])
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("fingerprint") && err.contains("recipe.toml"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_recipes_are_refused_naming_the_file_and_key() {
    let dir = scratch("bad");
    let data = dataset(&dir, 10);
    let file = dir.join("typo.toml");
    let dataset_line = format!("dataset = {:?}\n", data.display().to_string());
    let refuse = |body: &str| {
        std::fs::write(&file, format!("{dataset_line}{body}")).unwrap();
        format!(
            "{:#}",
            resolved(&["--config", file.to_str().unwrap(), "--out", "x"]).unwrap_err()
        )
    };
    let err = refuse("[policy.training]\nstpes = 3\n");
    assert!(
        err.contains("typo.toml") && err.contains("unknown key `policy.training.stpes`"),
        "{err}"
    );
    let err = refuse("[policy.training]\nbatch_size = 0\n");
    assert!(
        err.contains("invalid config") && err.contains("training.batch_size"),
        "{err}"
    );
    let err = refuse("[policy.encoder.images]\nviews = 2\n");
    assert!(err.contains("invalid config") && err.contains("views"), "{err}");
    let err = refuse("preset = \"huge\"\n");
    assert!(err.contains("preset") && err.contains("cpu-small"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// A recipe may spell out a field at its default value (`rope = true`, `keypoint_drop = 0.0`):
/// such keys are known, never refused as unknown.
#[test]
fn recipe_keys_at_their_default_values_are_known() {
    let dir = scratch("defaults");
    let data = dataset(&dir, 10);
    let file = dir.join("defaults.toml");
    let body = "[policy.encoder]\nleft_only = false\nkeypoint_stage = \"c5\"\nkeypoint_drop = 0.0\n\
                [policy.encoder.transformer]\nrope = true\ncross_attention = true\n";
    std::fs::write(
        &file,
        format!("dataset = {:?}\n{body}", data.display().to_string()),
    )
    .unwrap();
    let recipe = resolved(&["--config", file.to_str().unwrap(), "--out", "x"]).unwrap();
    let sp_policy::encoder::EncoderConfig::Stereo(c) = &recipe.policy.encoder else {
        unreachable!("the default variant is stereo")
    };
    assert!(c.transformer.rope && c.transformer.cross_attention && !c.left_only);
    let _ = std::fs::remove_dir_all(&dir);
}

/// A LeRobot video dataset LeRobot itself wrote, its pair named by `--stereo`, trains through
/// the same path (the fixture of sp-data's video tests: 64x64 AV1, state 3-D, actions 2-D).
#[cfg(feature = "video")]
#[test]
fn a_lerobot_video_dataset_with_a_named_pair_trains() {
    let fixture = Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/tests/fixtures/lerobot-av1");
    let dir = scratch("video-stereo");
    let out = dir.join("run");
    let flags = [
        "--dataset",
        fixture.to_str().unwrap(),
        "--stereo",
        "view=head,left=observation.images.front_left,right=observation.images.front_right,baseline_m=0.06,intrinsics=60:60:32:32",
        "--steps",
        "2",
        "--batch-size",
        "2",
        "--out",
        out.to_str().unwrap(),
    ];
    let (args, given) = parse(&flags);
    let (recipe, dataset) = resolve(&args, &given).unwrap();
    assert_eq!(dataset.stereo_views(), ["head"]);
    assert_eq!(
        dataset.spec.cameras[0].calibration.as_ref().map(|c| c.baseline_m),
        Some(0.06)
    );
    assert_eq!(
        recipe.stereo.0["head"].left.as_deref(),
        Some("observation.images.front_left")
    );
    super::train(&recipe, &dataset, &out, false).unwrap();
    assert!(out.join("checkpoint").is_dir());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_depth_method_with_a_stereo_mapping_is_refused_by_name() {
    let dir = scratch("mapped-depth");
    let data = dataset(&dir, 3);
    let err = resolved(&[
        "--dataset",
        data.to_str().unwrap(),
        "--stereo",
        "view=top,left=observation.images.front_left",
        "--variant",
        "rgbd",
        "--out",
        dir.join("run").to_str().unwrap(),
    ])
    .unwrap_err()
    .to_string();
    assert!(
        err.contains("`rgbd` encoder reads depth") && err.contains("observation.images.front_left"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// torchvision's ResNet18 state dict (hash weights of its names and shapes, as
/// crates/vision's backbone fixture records them) written to `path`.
fn torchvision_resnet18(path: &Path) {
    let fixture =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../vision/tests/fixtures/backbones.safetensors");
    sp_testing::write_hashed_state_dict(path, &sp_testing::metadata_json(fixture, "weights.resnet18"));
}

/// A scratch folder with a dataset, torchvision ResNet18 weights and a run folder's path.
struct PretrainedRun {
    dir: PathBuf,
    data: PathBuf,
    weights: PathBuf,
    out: PathBuf,
}

impl PretrainedRun {
    fn new(name: &str) -> Self {
        let dir = scratch(name);
        let data = dataset(&dir, 10);
        let weights = dir.join("resnet18.safetensors");
        torchvision_resnet18(&weights);
        Self {
            out: dir.join("run"),
            dir,
            data,
            weights,
        }
    }
}

#[test]
fn a_pretrained_resnet18_is_loaded_recorded_frozen_and_checked_again() {
    use sp_policy::encoder::{Backbone, EncoderConfig};
    use sp_vision::{Norm2d, NormKind};

    let PretrainedRun {
        dir,
        data,
        weights,
        out,
    } = PretrainedRun::new("pretrained");
    let (args, given) = parse(&[
        "--dataset",
        data.to_str().unwrap(),
        "--backbone",
        "resnet18",
        "--backbone-weights",
        weights.to_str().unwrap(),
        "--steps",
        "2",
        "--batch-size",
        "2",
        "--out",
        out.to_str().unwrap(),
    ]);
    let (recipe, dataset) = resolve(&args, &given).unwrap();
    let EncoderConfig::Stereo(c) = &recipe.policy.encoder else {
        unreachable!("the default variant is stereo")
    };
    let file = c.backbone_weights.as_ref().unwrap();
    assert_eq!((file.backbone, &file.path), (Backbone::Resnet18, &weights));
    assert_eq!(file.sha256, sp_weights::file_sha256(&weights).unwrap());
    assert_eq!(
        (c.backbone.norm, c.backbone.base_width),
        (NormKind::FrozenBatch, 64)
    );
    assert!(c.pixel_norm.is_some());

    super::train(&recipe, &dataset, &out, false).unwrap();
    let policy =
        sp_policy::DiffusionPolicy::load(&out.join("checkpoint"), &burn::prelude::Device::flex()).unwrap();
    assert_eq!(policy.config(), &recipe.policy, "the checkpoint records the file");
    let Some(sp_policy::encoder::ObsEncoderModule::Stereo(stereo)) = &policy.encoder else {
        unreachable!()
    };
    // The convolutions train on from the file's weights ...
    let cnn = stereo.views[0].backbone.as_ref().unwrap();
    let conv1 = sp_testing::values(cnn.conv1.weight.val());
    let start = sp_testing::hash_weights("conv1.weight", &[64, 3, 7, 7]);
    let moved = sp_testing::max_abs_diff(&conv1, &start);
    assert!(moved > 0.0 && moved < 1e-2, "conv1 moved by {moved}");
    // ... and BatchNorm stays at the file's statistics and affine.
    let Norm2d::FrozenBatch(bn) = &cnn.layer4[1].bn2 else {
        unreachable!()
    };
    for (name, param) in [("running_var", &bn.running_var), ("weight", &bn.weight)] {
        let expected = sp_testing::hash_weights(&format!("layer4.1.bn2.{name}"), &[512]);
        assert_eq!(sp_testing::values(param.val()), expected, "{name}");
    }

    // Another file under the same name is refused when a run starts from the recipe again.
    std::fs::write(&weights, b"not the weights").unwrap();
    let (args, given) = parse(&[
        "--config",
        out.join("recipe.toml").to_str().unwrap(),
        "--out",
        dir.join("again").to_str().unwrap(),
    ]);
    let (recipe, dataset) = resolve(&args, &given).unwrap();
    let err = format!(
        "{:#}",
        super::train(&recipe, &dataset, &dir.join("again"), false).unwrap_err()
    );
    assert!(err.contains("has changed since the run recorded it"), "{err}");

    // Into an encoder that has no such backbone: refused by name.
    torchvision_resnet18(&weights);
    let (args, given) = parse(&[
        "--dataset",
        data.to_str().unwrap(),
        "--variant",
        "pcd-dp3",
        "--backbone",
        "resnet18",
        "--backbone-weights",
        weights.to_str().unwrap(),
        "--out",
        "x",
    ]);
    let err = format!("{:#}", resolve(&args, &given).unwrap_err());
    assert!(err.contains("resnet18") && err.contains("pcd-dp3"), "{err}");

    // A CNN has no ViT role.
    let (args, given) = parse(&[
        "--dataset",
        data.to_str().unwrap(),
        "--backbone",
        "resnet18",
        "--backbone-weights",
        weights.to_str().unwrap(),
        "--vit-role",
        "tokens",
        "--out",
        "x",
    ]);
    let err = format!("{:#}", resolve(&args, &given).unwrap_err());
    assert!(err.contains("--vit-role") && err.contains("CNN"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// `--freeze-backbone`: the pretrained ResNet18 is a fixed feature extractor (its weights are
/// the file's after training, and stay frozen when the checkpoint is loaded again) while the
/// rest trains; a CNN without a file, and an encoder without a CNN, are refused by name.
#[test]
fn a_frozen_pretrained_backbone_stays_the_files_while_the_rest_trains() {
    use sp_policy::encoder::{EncoderConfig, ObsEncoderModule};

    let PretrainedRun {
        dir,
        data,
        weights,
        out,
    } = PretrainedRun::new("frozen-backbone");
    let flags = |extra: &[&str]| {
        let mut all = vec![
            "--dataset",
            data.to_str().unwrap(),
            "--steps",
            "2",
            "--batch-size",
            "2",
            "--out",
            out.to_str().unwrap(),
        ];
        all.extend_from_slice(extra);
        parse(&all)
    };
    let pretrained = [
        "--backbone",
        "resnet18",
        "--backbone-weights",
        weights.to_str().unwrap(),
    ];
    let frozen = [&pretrained[..], &["--freeze-backbone"][..]].concat();
    let (args, given) = flags(&frozen);
    let (recipe, dataset) = resolve(&args, &given).unwrap();
    let EncoderConfig::Stereo(c) = &recipe.policy.encoder else {
        unreachable!("the default variant is stereo")
    };
    assert!(c.freeze_backbone);

    super::train(&recipe, &dataset, &out, false).unwrap();
    let device = burn::prelude::Device::flex().autodiff();
    let policy = sp_policy::DiffusionPolicy::load(&out.join("checkpoint"), &device).unwrap();
    let Some(ObsEncoderModule::Stereo(stereo)) = &policy.encoder else {
        unreachable!()
    };
    let view = &stereo.views[0];
    let cnn = view.backbone.as_ref().unwrap();
    let conv1 = sp_testing::values(cnn.conv1.weight.val());
    assert_eq!(
        conv1,
        sp_testing::hash_weights("conv1.weight", &[64, 3, 7, 7]),
        "unmoved"
    );
    assert!(
        !cnn.layer3[0].conv2.weight.is_require_grad(),
        "still frozen when loaded"
    );
    assert!(
        view.fpn.inner_blocks[0].weight.is_require_grad(),
        "the FPN trains"
    );

    // Frozen without a file: refused by the recipe key.
    let (args, given) = flags(&["--config", out.join("recipe.toml").to_str().unwrap()]);
    let (mut recipe, _) = resolve(&args, &given).unwrap();
    let EncoderConfig::Stereo(c) = &mut recipe.policy.encoder else {
        unreachable!()
    };
    c.backbone_weights = None;
    let err = recipe.policy.validate().unwrap_err().to_string();
    assert!(
        err.contains("encoder.freeze_backbone") && err.contains("backbone_weights"),
        "{err}"
    );
    // An encoder without a CNN to freeze.
    let (args, given) = flags(&[&frozen[..], &["--variant", "pcd-dp3"][..]].concat());
    let err = format!("{:#}", resolve(&args, &given).unwrap_err());
    assert!(err.contains("pcd-dp3"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}
