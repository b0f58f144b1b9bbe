//! Command-line values: every enum is parsed by its serde (kebab-case) name, the same name that
//! configuration files and `inspect` output use.

use serde::de::DeserializeOwned;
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

/// The benchmark scene and its cameras (shared by `render`, `collect`, `eval`, `demo`).
#[derive(clap::Args, Debug, Clone)]
pub struct SceneArgs {
    #[arg(long, default_value = "reach", value_parser = kebab::<TaskKind>)]
    pub task: TaskKind,
    /// External stereo baseline in metres.
    #[arg(long, default_value_t = 0.06)]
    pub baseline: f64,
    /// Metres from the external rig to the workspace centre.
    #[arg(long, default_value_t = 0.8)]
    pub distance: f64,
    #[arg(long, default_value = "frontview", value_parser = kebab::<ViewAngle>)]
    pub angle: ViewAngle,
    /// Image height and width.
    #[arg(long, num_args = 2, value_names = ["H", "W"], default_values_t = [64, 64])]
    pub image_size: Vec<usize>,
    /// Add the wrist stereo camera (2 cm baseline) as a second view.
    #[arg(long)]
    pub wrist: bool,
}

impl SceneArgs {
    pub fn env_config(&self, depth: bool) -> EnvConfig {
        EnvConfig {
            rig: RigConfig {
                baseline: self.baseline,
                distance: self.distance,
                angle: self.angle,
                image_size: [self.image_size[0], self.image_size[1]],
                ..RigConfig::default()
            },
            wrist: self.wrist,
            depth,
            ..EnvConfig::new(self.task)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use sp_diffusion::UnetPreset;

    #[test]
    fn parses_serde_names_and_lists_the_choices() {
        assert_eq!(kebab::<UnetPreset>("cpu-small"), Ok(UnetPreset::CpuSmall));
        let err = kebab::<UnetPreset>("huge").unwrap_err();
        assert!(err.contains("cpu-small") && err.contains("paper"), "{err}");
    }
}
