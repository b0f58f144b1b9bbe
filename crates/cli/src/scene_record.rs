//! The scene a dataset was recorded in, kept beside it (`collect`) and beside every checkpoint
//! trained on it (`train`), so that a run's periodic evaluations and `eval` render the rig the
//! policy was trained on unless a flag says otherwise (a policy trained on a 6 cm baseline and
//! evaluated on the default 9 cm one scores the wrong number, silently).

use std::path::Path;

use anyhow::Context;
use sp_sim::EnvConfig;

use crate::args::SceneArgs;
use crate::recipe::Given;

/// In a dataset folder (LeRobot ignores it).
pub const DATASET_FILE: &str = "meta/stereopolicy_scene.json";
/// In a checkpoint folder.
pub const CHECKPOINT_FILE: &str = "scene.json";

impl SceneArgs {
    /// The scene flags that give `env` (its depth switch and control rate are not scene).
    pub fn of_env(env: &EnvConfig) -> Self {
        Self {
            task: env.task,
            baseline_m: env.rig.baseline_m,
            distance_m: env.rig.distance_m,
            angle: env.rig.angle,
            image_size: env.rig.image_size.to_vec(),
            wrist: env.wrist,
            depth_model: env.depth_model,
            object_material: env.object_material,
        }
    }

    /// These flags where `given` names them, `recorded` elsewhere.
    pub fn over(&self, recorded: &SceneArgs, given: &Given) -> anyhow::Result<SceneArgs> {
        let mut scene = serde_json::to_value(recorded)?;
        let flags = serde_json::to_value(self)?;
        if let (Some(scene), Some(flags)) = (scene.as_object_mut(), flags.as_object()) {
            for (field, value) in flags.iter().filter(|(field, _)| given.contains(field)) {
                scene.insert(field.clone(), value.clone());
            }
        }
        Ok(serde_json::from_value(scene)?)
    }
}

pub fn write(path: &Path, scene: &SceneArgs) -> anyhow::Result<()> {
    let json = serde_json::to_string_pretty(scene)?;
    sp_io::write_bytes_atomically(path, json.as_bytes())
        .with_context(|| format!("writing {}", path.display()))
}

/// The scene recorded at `path`; None when there is no record (data not from `collect`).
pub fn read(path: &Path) -> anyhow::Result<Option<SceneArgs>> {
    if !path.exists() {
        return Ok(None);
    }
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let scene =
        serde_json::from_str(&text).with_context(|| format!("{}: not a scene record", path.display()))?;
    Ok(Some(scene))
}

/// The scene to evaluate a policy in: the flags where given, else the scene its training data
/// was recorded in, else the flags' defaults. Says so when a given flag departs from the record.
pub fn evaluation_scene(
    flags: &SceneArgs,
    given: &Given,
    record: Option<&Path>,
) -> anyhow::Result<SceneArgs> {
    let Some(recorded) = record.map(read).transpose()?.flatten() else {
        return Ok(flags.clone());
    };
    let scene = flags.over(&recorded, given)?;
    if scene != recorded {
        eprintln!(
            "note: evaluating in another scene than the policy's training data was recorded in: {} (recorded: {})",
            serde_json::to_string(&scene)?,
            serde_json::to_string(&recorded)?
        );
    }
    Ok(scene)
}
