//! Diffusion Policy's run config (`config.json`, the resolved hydra config that
//! tools/export_diffusion_policy.py writes), its `policy` section read into the fields a
//! translation needs and translated into our [`PolicyConfig`]. Defaults are
//! `DiffusionUnetHybridImagePolicy.__init__`'s and diffusers' where a config leaves a field out.
//! Anything our network cannot run the same way is refused by its dotted key.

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

/// The policy class whose checkpoints are imported: the UNet over robomimic's image encoder.
pub const POLICY_CLASS: &str = "DiffusionUnetHybridImagePolicy";
/// robomimic's visual core as DP configures it: 32 spatial-softmax keypoints, a Linear to 64.
const KEYPOINTS: usize = 32;
const CAMERA_FEATURES: usize = 64;

/// The top level of the file: only the policy section is read.
#[derive(Debug, Clone, Deserialize)]
pub struct DiffusionPolicyRun {
    pub policy: PolicySection,
}

/// `policy:` of a DP config (`_target_` names the class).
#[derive(Debug, Clone, Deserialize)]
pub struct PolicySection {
    #[serde(rename = "_target_")]
    pub target: String,
    pub shape_meta: ShapeMeta,
    pub noise_scheduler: NoiseScheduler,
    pub horizon: usize,
    pub n_action_steps: usize,
    pub n_obs_steps: usize,
    #[serde(default)]
    pub num_inference_steps: Option<usize>,
    #[serde(default = "yes")]
    pub obs_as_global_cond: bool,
    /// Absent: DP's default (76, 76); null: no crop.
    #[serde(default = "default_crop", deserialize_with = "nullable")]
    pub crop_shape: Option<[usize; 2]>,
    #[serde(default = "default_step_embed")]
    pub diffusion_step_embed_dim: usize,
    #[serde(default = "default_down_dims")]
    pub down_dims: Vec<usize>,
    #[serde(default = "default_kernel")]
    pub kernel_size: usize,
    #[serde(default = "default_groups")]
    pub n_groups: usize,
    #[serde(default = "yes")]
    pub cond_predict_scale: bool,
    #[serde(default)]
    pub obs_encoder_group_norm: bool,
    #[serde(default)]
    pub eval_fixed_crop: bool,
}

/// `shape_meta`: the observation keys in the order the condition stacks them, and the action.
#[derive(Debug, Clone, Deserialize)]
pub struct ShapeMeta {
    pub obs: InOrder<ObsKey>,
    pub action: Shape,
}

#[derive(Debug, Clone, Deserialize)]
pub struct ObsKey {
    pub shape: Vec<usize>,
    /// `rgb` or `low_dim` (DP's default).
    #[serde(rename = "type", default = "low_dim")]
    pub kind: String,
}

#[derive(Debug, Clone, Deserialize)]
pub struct Shape {
    pub shape: Vec<usize>,
}

/// `noise_scheduler:`, a diffusers scheduler by `_target_` and its arguments.
#[derive(Debug, Clone, Deserialize)]
pub struct NoiseScheduler {
    #[serde(rename = "_target_")]
    pub target: String,
    #[serde(default = "default_train_steps")]
    pub num_train_timesteps: usize,
    #[serde(default = "default_beta_start")]
    pub beta_start: f32,
    #[serde(default = "default_beta_end")]
    pub beta_end: f32,
    #[serde(default = "default_beta_schedule")]
    pub beta_schedule: String,
    #[serde(default = "default_variance")]
    pub variance_type: String,
    #[serde(default = "yes")]
    pub clip_sample: bool,
    #[serde(default = "default_clip_range")]
    pub clip_sample_range: f32,
    #[serde(default = "default_prediction")]
    pub prediction_type: String,
    #[serde(default = "yes")]
    pub set_alpha_to_one: bool,
    #[serde(default)]
    pub steps_offset: usize,
}

fn yes() -> bool {
    true
}
fn default_crop() -> Option<[usize; 2]> {
    Some([76, 76])
}
fn nullable<'de, D: serde::Deserializer<'de>>(d: D) -> Result<Option<[usize; 2]>, D::Error> {
    Option::<[usize; 2]>::deserialize(d)
}
fn default_step_embed() -> usize {
    256
}
fn default_down_dims() -> Vec<usize> {
    vec![256, 512, 1024]
}
fn default_kernel() -> usize {
    5
}
fn default_groups() -> usize {
    8
}
fn low_dim() -> String {
    "low_dim".into()
}
fn default_train_steps() -> usize {
    1000
}
fn default_beta_start() -> f32 {
    1e-4
}
fn default_beta_end() -> f32 {
    0.02
}
fn default_beta_schedule() -> String {
    "linear".into()
}
fn default_variance() -> String {
    "fixed_small".into()
}
fn default_clip_range() -> f32 {
    1.0
}
fn default_prediction() -> String {
    "epsilon".into()
}

impl DiffusionPolicyRun {
    pub fn read(path: &Path) -> Result<Self, ImportError> {
        let text = std::fs::read_to_string(path).map_err(|e| ImportError::file(path, e.to_string()))?;
        serde_json::from_str(&text).map_err(|e| ImportError::file(path, e.to_string()))
    }
}

/// What the rest of an import needs to know about the DP policy.
#[derive(Debug, Clone)]
pub struct Translation {
    pub config: PolicyConfig,
    /// The `rgb` keys in `shape_meta` order (our views, in order).
    pub cameras: Vec<String>,
    /// The `low_dim` keys and their sizes in `shape_meta` order: our state is their
    /// concatenation.
    pub states: Vec<(String, usize)>,
    /// Every observation key in `shape_meta` order with its width in one step of the condition.
    pub condition: Vec<(String, usize)>,
    /// FiLM with scale and bias (`cond_predict_scale`) rather than bias only.
    pub film_scale: bool,
}

/// Translates the policy section of `run` (read from `path`), refusing what we cannot run.
pub fn translate(run: &DiffusionPolicyRun, path: &Path) -> Result<Translation, ImportError> {
    let p = &run.policy;
    let refuse = |key: &str, reason: String| Err(ImportError::key(path, &format!("policy.{key}"), reason));
    if !p.target.ends_with(&format!(".{POLICY_CLASS}")) && p.target != POLICY_CLASS {
        return refuse(
            "_target_",
            format!(
                "is {:?}; only {POLICY_CLASS} (the UNet over robomimic's image encoder, DP's image configs) is imported",
                p.target
            ),
        );
    }
    if !p.obs_as_global_cond {
        return refuse(
            "obs_as_global_cond",
            "is false: conditioning by inpainting the observation features is not built (only the global condition)".into(),
        );
    }
    let mut cameras = Vec::new();
    let mut states = Vec::new();
    let mut condition = Vec::new();
    for (key, obs) in &p.shape_meta.obs.0 {
        match obs.kind.as_str() {
            "rgb" => {
                cameras.push((key.clone(), obs.shape.clone()));
                condition.push((key.clone(), CAMERA_FEATURES));
            }
            "low_dim" => {
                let [dim] = obs.shape[..] else {
                    return refuse(
                        &format!("shape_meta.obs.{key}.shape"),
                        format!("is {:?}; a low_dim observation is a vector", obs.shape),
                    );
                };
                states.push((key.clone(), dim));
                condition.push((key.clone(), dim));
            }
            other => {
                return refuse(
                    &format!("shape_meta.obs.{key}.type"),
                    format!("is {other:?}; DP's hybrid image policy reads rgb and low_dim observations"),
                );
            }
        }
    }
    let Some((first_key, first)) = cameras.first() else {
        return refuse("shape_meta.obs", "has no rgb observation".into());
    };
    let [3, h, w] = first.as_slice() else {
        return refuse(
            &format!("shape_meta.obs.{first_key}.shape"),
            format!("is {first:?}; cameras must be (3, H, W)"),
        );
    };
    let image_size = [*h, *w];
    if let Some((key, shape)) = cameras.iter().find(|(_, s)| s != first) {
        return refuse(
            &format!("shape_meta.obs.{key}.shape"),
            format!("is {shape:?}, {first_key} is {first:?}: every camera must have one size"),
        );
    }
    let [action_dim] = p.shape_meta.action.shape[..] else {
        return refuse(
            "shape_meta.action.shape",
            format!("is {:?}; the action is a vector", p.shape_meta.action.shape),
        );
    };
    let crop_size = match p.crop_shape {
        Some(crop) if !p.eval_fixed_crop => {
            return refuse(
                "eval_fixed_crop",
                format!(
                    "is false: the policy evaluates on random {crop:?} crops (robomimic's CropRandomizer) where ours takes the centre crop; set it to true in config.json to run this policy on centre crops, as DP's own image configs do"
                ),
            );
        }
        Some(crop) => crop,
        None => image_size,
    };
    check_centre_crop(image_size, crop_size, path, "policy.crop_shape")?;
    let scheduler = scheduler(&p.noise_scheduler, p.num_inference_steps, path)?;
    let encoder = EncoderConfig::Rgb(RgbEncoderConfig {
        images: ImageConfig {
            views: cameras.len(),
            image_size,
            crop_size,
        },
        backbone: ResNet18Config {
            // DP swaps BatchNorm for GroupNorm(C / 16) when asked; otherwise BatchNorm runs on
            // its running statistics at evaluation.
            norm: if p.obs_encoder_group_norm {
                NormKind::Group
            } else {
                NormKind::FrozenBatch
            },
            base_width: 64,
        },
        keypoints: KEYPOINTS,
        feature_dim: CAMERA_FEATURES,
        right_as_camera: false,
        pixel_norm: Vec::new(),
        backbone_weights: None,
        freeze_backbone: false,
    });
    let config = PolicyConfig {
        encoder,
        state_dim: states.iter().map(|(_, d)| d).sum(),
        action_dim,
        obs_steps: p.n_obs_steps,
        horizon: p.horizon,
        action_steps: p.n_action_steps,
        unet: UnetArchitecture {
            down_dims: p.down_dims.clone(),
            kernel_size: p.kernel_size,
            n_groups: p.n_groups,
            step_embed_dim: p.diffusion_step_embed_dim,
        },
        scheduler,
        training: TrainingConfig::diffusion_policy(),
    };
    config.validate()?;
    Ok(Translation {
        config,
        cameras: cameras.into_iter().map(|(k, _)| k).collect(),
        states,
        condition,
        film_scale: p.cond_predict_scale,
    })
}

/// The diffusers scheduler DP builds from `noise_scheduler._target_` and its arguments, with
/// the policy's `num_inference_steps` (None: every training step, as DP).
fn scheduler(
    s: &NoiseScheduler,
    inference_steps: Option<usize>,
    path: &Path,
) -> Result<SchedulerConfig, ImportError> {
    let refuse = |key: &str, reason: String| {
        Err(ImportError::key(
            path,
            &format!("policy.noise_scheduler.{key}"),
            reason,
        ))
    };
    let class = s.target.rsplit('.').next().unwrap_or_default();
    let kind = match class {
        "DDPMScheduler" => SchedulerKind::Ddpm,
        "DDIMScheduler" => SchedulerKind::Ddim,
        _ => {
            return refuse(
                "_target_",
                format!("is {:?}; DDPMScheduler and DDIMScheduler are built", s.target),
            );
        }
    };
    if kind == SchedulerKind::Ddpm && s.variance_type != "fixed_small" {
        return refuse(
            "variance_type",
            format!("is {:?}; our DDPM samples with fixed_small", s.variance_type),
        );
    }
    if kind == SchedulerKind::Ddim && s.steps_offset != 0 {
        return refuse(
            "steps_offset",
            format!("is {}; our DDIM steps from offset 0", s.steps_offset),
        );
    }
    DiffusersScheduler {
        key: "policy.noise_scheduler.",
        kind,
        num_train_timesteps: s.num_train_timesteps,
        beta_schedule: &s.beta_schedule,
        beta_start: s.beta_start,
        beta_end: s.beta_end,
        prediction_type: &s.prediction_type,
        clip_sample: s.clip_sample,
        clip_sample_range: s.clip_sample_range,
        inference_steps,
        // DDPM has no such switch; DDIM's default is true.
        set_alpha_to_one: kind == SchedulerKind::Ddpm || s.set_alpha_to_one,
    }
    .translate(path)
}
