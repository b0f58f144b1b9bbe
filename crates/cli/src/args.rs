//! Command-line values: every enum is parsed by its serde (kebab-case) name, the same name that
//! configuration files and `inspect` output use.

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use sp_sim::depth_sensor::DepthModel;
use sp_sim::material::ObjectMaterial;
use sp_sim::{EnvConfig, RigConfig, TaskKind, ViewAngle};

/// Parses `s` as the serde name of a `T` variant; the error lists the accepted names.
pub fn kebab<T: DeserializeOwned>(s: &str) -> Result<T, String> {
    serde_json::from_value(serde_json::Value::String(s.to_string())).map_err(|e| e.to_string())
}

/// The kebab-case name serde gives a unit variant (`multi-view`, `cpu-small`): the inverse of
/// [`kebab`].
pub fn kebab_name<T: serde::Serialize>(value: &T) -> String {
    serde_json::to_value(value)
        .ok()
        .and_then(|v| v.as_str().map(str::to_string))
        .unwrap_or_default()
}

/// A sampler by its label (`ddpm`, `ddim-16`).
pub fn scheduler(s: &str) -> Result<sp_diffusion::SchedulerConfig, String> {
    sp_diffusion::SchedulerConfig::from_label(s).map_err(|e| e.to_string())
}

/// The benchmark scene and its cameras (shared by `render`, `collect`, `eval`, `demo` and the
/// periodic evaluations of `train`); a recipe file's `[scene]` table has the same fields.
/// Defaults are [`SceneArgs::default`]'s.
#[derive(clap::Args, Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SceneArgs {
    #[arg(long, default_value_t = SceneArgs::default().task, value_parser = kebab::<TaskKind>)]
    pub task: TaskKind,
    /// External stereo baseline in metres.
    #[arg(long = "baseline-m", default_value_t = SceneArgs::default().baseline_m)]
    pub baseline_m: f64,
    /// Metres from the external rig to the workspace centre.
    #[arg(long = "distance-m", default_value_t = SceneArgs::default().distance_m)]
    pub distance_m: f64,
    #[arg(long, default_value_t = SceneArgs::default().angle, value_parser = kebab::<ViewAngle>)]
    pub angle: ViewAngle,
    /// Image height and width.
    #[arg(long, num_args = 2, value_names = ["H", "W"], default_values_t = SceneArgs::default().image_size)]
    pub image_size: Vec<usize>,
    /// Add the wrist stereo camera (2 cm baseline) as a second view; on ALOHA (`--aloha`), a pair
    /// on each gripper (3 cm) as the second and third views.
    #[arg(long)]
    pub wrist: bool,
    /// The depth recorded and observed (depth and point-cloud policies read it): `perfect` as
    /// rendered, or `sensor`, an Intel RealSense D435's range, depth-squared noise and edge
    /// dropouts (sp_sim::depth_sensor).
    #[arg(long, default_value_t = SceneArgs::default().depth_model, value_parser = kebab::<DepthModel>)]
    #[serde(default)]
    pub depth_model: DepthModel,
    /// What the task's object is made of: `default`, or `glass` / `steel` (transparent or
    /// polished in the images; no return in sensor depth, as the paper's glass and steel cups).
    #[arg(long, default_value_t = SceneArgs::default().object_material, value_parser = kebab::<ObjectMaterial>)]
    #[serde(default)]
    pub object_material: ObjectMaterial,
}

impl Default for SceneArgs {
    /// `reach` with [`RigConfig::default`]'s rig and no wrist camera.
    fn default() -> Self {
        let rig = RigConfig::default();
        Self {
            task: TaskKind::Reach,
            baseline_m: rig.baseline_m,
            distance_m: rig.distance_m,
            angle: rig.angle,
            image_size: rig.image_size.to_vec(),
            wrist: false,
            depth_model: DepthModel::Perfect,
            object_material: ObjectMaterial::Default,
        }
    }
}

impl SceneArgs {
    /// The scene without depth rendering.
    pub fn env_config(&self) -> EnvConfig {
        EnvConfig {
            rig: RigConfig {
                baseline_m: self.baseline_m,
                distance_m: self.distance_m,
                angle: self.angle,
                image_size: [self.image_size[0], self.image_size[1]],
                ..RigConfig::default()
            },
            wrist: self.wrist,
            depth_model: self.depth_model,
            object_material: self.object_material,
            ..EnvConfig::new(self.task)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use sp_policy::PolicyPreset;

    #[test]
    fn parses_serde_names_and_lists_the_choices() {
        assert_eq!(kebab::<PolicyPreset>("cpu-small"), Ok(PolicyPreset::CpuSmall));
        let err = kebab::<PolicyPreset>("huge").unwrap_err();
        assert!(err.contains("cpu-small") && err.contains("paper"), "{err}");
    }
}
