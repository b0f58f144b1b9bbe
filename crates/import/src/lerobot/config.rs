//! LeRobot's `config.json` of a `DiffusionPolicy` (the draccus dump of `DiffusionConfig`),
//! read into the fields a translation needs and translated into our [`PolicyConfig`]. Anything
//! our network cannot run the same way is refused by its field name.

use std::path::Path;

use serde::Deserialize;
use sp_diffusion::{SchedulerConfig, SchedulerKind, UnetArchitecture};
use sp_policy::encoder::{EncoderConfig, ImageConfig, RgbEncoderConfig};
use sp_policy::{PolicyConfig, TrainingConfig};
use sp_vision::{NormKind, ResNet18Config};

use crate::ImportError;
use crate::ordered::InOrder;
use crate::rgb_encoder::check_centre_crop;
use crate::scheduler::DiffusersScheduler;

/// One entry of `input_features` / `output_features`.
#[derive(Debug, Clone, Deserialize)]
pub struct Feature {
    /// VISUAL, STATE, ENV, ACTION, ...
    #[serde(rename = "type")]
    pub kind: String,
    pub shape: Vec<usize>,
}

/// Features in the file's order: LeRobot stacks its cameras in this order.
pub type Features = InOrder<Feature>;

impl Features {
    fn of_kind<'a>(&'a self, kind: &'a str) -> impl Iterator<Item = &'a (String, Feature)> + 'a {
        self.0.iter().filter(move |(_, f)| f.kind == kind)
    }
}

/// The fields of LeRobot 0.4's `DiffusionConfig` that decide the network, its inputs and its
/// sampler. Training-only fields are not read.
#[derive(Debug, Clone, Deserialize)]
pub struct LeRobotDiffusionConfig {
    #[serde(rename = "type")]
    pub kind: String,
    pub n_obs_steps: usize,
    pub horizon: usize,
    pub n_action_steps: usize,
    pub input_features: Features,
    pub output_features: Features,
    pub vision_backbone: String,
    #[serde(default)]
    pub resize_shape: Option<[usize; 2]>,
    #[serde(default)]
    pub crop_shape: Option<[usize; 2]>,
    pub use_group_norm: bool,
    pub spatial_softmax_num_keypoints: usize,
    pub use_separate_rgb_encoder_per_camera: bool,
    pub down_dims: Vec<usize>,
    pub kernel_size: usize,
    pub n_groups: usize,
    pub diffusion_step_embed_dim: usize,
    pub use_film_scale_modulation: bool,
    pub noise_scheduler_type: String,
    pub num_train_timesteps: usize,
    pub beta_schedule: String,
    pub beta_start: f32,
    pub beta_end: f32,
    pub prediction_type: String,
    pub clip_sample: bool,
    pub clip_sample_range: f32,
    #[serde(default)]
    pub num_inference_steps: Option<usize>,
}

impl LeRobotDiffusionConfig {
    pub fn read(path: &Path) -> Result<Self, ImportError> {
        let text = std::fs::read_to_string(path).map_err(|e| ImportError::file(path, e.to_string()))?;
        let kind: serde_json::Value =
            serde_json::from_str(&text).map_err(|e| ImportError::file(path, format!("is not JSON: {e}")))?;
        match kind.get("type").and_then(|t| t.as_str()) {
            Some("diffusion") => {}
            other => {
                return Err(ImportError::key(
                    path,
                    "type",
                    format!("is {other:?}: only LeRobot's `diffusion` policy can be imported"),
                ));
            }
        }
        serde_json::from_str(&text).map_err(|e| ImportError::file(path, e.to_string()))
    }
}

/// What the rest of an import needs to know about the LeRobot policy.
#[derive(Debug, Clone)]
pub struct Translation {
    /// Our policy's configuration.
    pub config: PolicyConfig,
    /// The VISUAL feature keys, in LeRobot's camera order (our views, in order).
    pub cameras: Vec<String>,
    /// The STATE feature key (`observation.state`).
    pub state_key: String,
    /// The ACTION feature key (`action`).
    pub action_key: String,
    /// One camera encoder for every camera (LeRobot's default) rather than one each.
    pub shared_encoder: bool,
    /// FiLM with scale and bias (LeRobot's default) rather than bias only.
    pub film_scale: bool,
}

/// Translates `file` (read from `path`) into our configuration, refusing what we cannot run.
pub fn translate(file: &LeRobotDiffusionConfig, path: &Path) -> Result<Translation, ImportError> {
    let refuse = |key: &str, reason: String| Err(ImportError::key(path, key, reason));
    if let Some((key, f)) = file
        .input_features
        .0
        .iter()
        .find(|(_, f)| !matches!(f.kind.as_str(), "VISUAL" | "STATE"))
    {
        return refuse(
            &format!("input_features.{key}"),
            format!(
                "is a {} feature; imported policies read cameras (VISUAL) and one state (STATE) only",
                f.kind
            ),
        );
    }
    let states: Vec<_> = file.input_features.of_kind("STATE").collect();
    let [(state_key, state)] = states.as_slice() else {
        return refuse(
            "input_features",
            format!("holds {} STATE features; exactly one is needed", states.len()),
        );
    };
    let actions: Vec<_> = file.output_features.of_kind("ACTION").collect();
    let ([(action_key, action)], 1) = (actions.as_slice(), file.output_features.0.len()) else {
        return refuse("output_features", "must hold exactly one ACTION feature".into());
    };
    let (Some(&state_dim), Some(&action_dim)) = (state.shape.first(), action.shape.first()) else {
        return refuse("input_features", "the state and the action need a shape".into());
    };
    if state.shape.len() != 1 || action.shape.len() != 1 {
        return refuse(
            "input_features",
            format!(
                "state {:?} and action {:?} must be vectors",
                state.shape, action.shape
            ),
        );
    }
    let cameras: Vec<_> = file.input_features.of_kind("VISUAL").collect();
    let Some((first_key, first)) = cameras.first() else {
        return refuse(
            "input_features",
            "has no camera (VISUAL feature): LeRobot's image-free variant reads environment state, which is not imported".into(),
        );
    };
    let [3, h, w] = first.shape.as_slice() else {
        return refuse(
            &format!("input_features.{first_key}.shape"),
            format!("is {:?}; cameras must be (3, H, W)", first.shape),
        );
    };
    let image_size = [*h, *w];
    if let Some((key, f)) = cameras.iter().find(|(_, f)| f.shape != first.shape) {
        return refuse(
            &format!("input_features.{key}.shape"),
            format!(
                "is {:?}, {first_key} is {:?}: every camera must have one size",
                f.shape, first.shape
            ),
        );
    }
    if file.vision_backbone != "resnet18" {
        return refuse(
            "vision_backbone",
            format!("is {:?}; only resnet18 is built here", file.vision_backbone),
        );
    }
    if let Some(resize) = file.resize_shape.filter(|r| *r != image_size) {
        return refuse(
            "resize_shape",
            format!(
                "is {resize:?}: resizing inside the policy (torchvision's antialiased bilinear) is not built; images are {image_size:?}"
            ),
        );
    }
    let crop_size = file.crop_shape.unwrap_or(image_size);
    check_centre_crop(image_size, crop_size, path, "crop_shape")?;
    let scheduler = scheduler(file, path)?;
    let views = cameras.len();
    let keypoints = file.spatial_softmax_num_keypoints;
    let encoder = EncoderConfig::Rgb(RgbEncoderConfig {
        images: ImageConfig {
            views,
            image_size,
            crop_size,
        },
        backbone: ResNet18Config {
            norm: if file.use_group_norm {
                NormKind::Group
            } else {
                NormKind::FrozenBatch
            },
            base_width: 64,
        },
        keypoints,
        feature_dim: 2 * keypoints,
        right_as_camera: false,
        pixel_norm: Vec::new(),
        backbone_weights: None,
        freeze_backbone: false,
    });
    let config = PolicyConfig {
        encoder,
        state_dim,
        action_dim,
        obs_steps: file.n_obs_steps,
        horizon: file.horizon,
        action_steps: file.n_action_steps,
        unet: UnetArchitecture {
            down_dims: file.down_dims.clone(),
            kernel_size: file.kernel_size,
            n_groups: file.n_groups,
            step_embed_dim: file.diffusion_step_embed_dim,
        },
        scheduler,
        training: TrainingConfig::diffusion_policy(),
    };
    config.validate()?;
    Ok(Translation {
        config,
        cameras: cameras.iter().map(|(k, _)| k.clone()).collect(),
        state_key: state_key.clone(),
        action_key: action_key.clone(),
        shared_encoder: !file.use_separate_rgb_encoder_per_camera,
        film_scale: file.use_film_scale_modulation,
    })
}

/// diffusers' DDPM / DDIM as LeRobot builds them: only the training schedule is configured,
/// DDIM runs with `set_alpha_to_one`, and `num_inference_steps` None means every training step.
fn scheduler(file: &LeRobotDiffusionConfig, path: &Path) -> Result<SchedulerConfig, ImportError> {
    let kind = match file.noise_scheduler_type.as_str() {
        "DDPM" => SchedulerKind::Ddpm,
        "DDIM" => SchedulerKind::Ddim,
        other => {
            return Err(ImportError::key(
                path,
                "noise_scheduler_type",
                format!("is {other:?}, which is not supported"),
            ));
        }
    };
    DiffusersScheduler {
        key: "",
        kind,
        num_train_timesteps: file.num_train_timesteps,
        beta_schedule: &file.beta_schedule,
        beta_start: file.beta_start,
        beta_end: file.beta_end,
        prediction_type: &file.prediction_type,
        clip_sample: file.clip_sample,
        clip_sample_range: file.clip_sample_range,
        inference_steps: file.num_inference_steps,
        set_alpha_to_one: true,
    }
    .translate(path)
}
