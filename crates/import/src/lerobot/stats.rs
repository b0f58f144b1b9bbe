//! The normalisation a LeRobot policy runs with: its pre-processor's `normalizer_processor`
//! step (state and cameras) and its post-processor's `unnormalizer_processor` step (actions),
//! each a JSON entry naming its modes and a safetensors file of statistics
//! (`<feature key>.<stat>`). Translated into our normalizers and per-camera pixel affines with
//! LeRobot's formulas, exactly.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::Deserialize;
use sp_policy::LinearNormalizer;
use sp_policy::encoder::PixelNorm;

use super::config::Translation;
use crate::ImportError;
use crate::tensors::{self, NamedTensor};

pub const PREPROCESSOR: &str = "policy_preprocessor.json";
pub const POSTPROCESSOR: &str = "policy_postprocessor.json";

/// Our form of the policy's normalisation.
#[derive(Debug, Clone)]
pub struct Normalization {
    pub state: LinearNormalizer,
    pub action: LinearNormalizer,
    /// One per camera, in the translation's camera order.
    pub pixels: Vec<PixelNorm>,
}

#[derive(Debug, Deserialize)]
struct Pipeline {
    steps: Vec<Step>,
}

#[derive(Debug, Deserialize)]
struct Step {
    #[serde(default)]
    registry_name: Option<String>,
    #[serde(default)]
    config: StepConfig,
    #[serde(default)]
    state_file: Option<String>,
}

#[derive(Debug, Default, Deserialize)]
struct StepConfig {
    #[serde(default = "default_eps")]
    eps: f32,
    /// Feature type (VISUAL, STATE, ACTION) -> mode (MEAN_STD, MIN_MAX, ...).
    #[serde(default)]
    norm_map: BTreeMap<String, String>,
}

fn default_eps() -> f32 {
    1e-8
}

/// The two statistics of a mode (mean and std, min and max, or two quantiles).
type StatPair = (Vec<f32>, Vec<f32>);

/// One normalising step: its modes, its epsilon and its statistics by feature key.
struct NormalizerStep {
    file: PathBuf,
    eps: f32,
    norm_map: BTreeMap<String, String>,
    stats: BTreeMap<String, NamedTensor>,
}

impl NormalizerStep {
    /// The step `registry` of the pipeline file `dir/name`.
    fn read(dir: &Path, name: &str, registry: &str) -> Result<Self, ImportError> {
        let path = dir.join(name);
        let text = std::fs::read_to_string(&path).map_err(|e| {
            ImportError::file(
                &path,
                format!("{e} (LeRobot writes it beside config.json since 0.4; older checkpoints keep their statistics in model.safetensors: convert them with LeRobot's processor/migrate_policy_normalization.py)"),
            )
        })?;
        let pipeline: Pipeline =
            serde_json::from_str(&text).map_err(|e| ImportError::file(&path, e.to_string()))?;
        let step = pipeline
            .steps
            .into_iter()
            .find(|s| s.registry_name.as_deref() == Some(registry))
            .ok_or_else(|| ImportError::key(&path, "steps", format!("has no `{registry}` step")))?;
        let state_file = step
            .state_file
            .ok_or_else(|| ImportError::key(&path, registry, "names no `state_file` of statistics"))?;
        let file = dir.join(&state_file);
        let stats = tensors::read(&file)?
            .into_iter()
            .map(|t| (t.name.clone(), t))
            .collect();
        Ok(Self {
            file,
            eps: step.config.eps,
            norm_map: step.config.norm_map,
            stats,
        })
    }

    /// The mode of a feature type; IDENTITY when the map does not name it (as LeRobot).
    fn mode(&self, kind: &str) -> &str {
        self.norm_map.get(kind).map_or("IDENTITY", String::as_str)
    }

    /// Statistic `stat` of feature `key` as `len` values, or None when absent.
    fn stat(&self, key: &str, stat: &str, len: usize) -> Result<Option<Vec<f32>>, ImportError> {
        let name = format!("{key}.{stat}");
        let Some(t) = self.stats.get(&name) else {
            return Ok(None);
        };
        if t.values.len() != len {
            return Err(ImportError::key(
                &self.file,
                &name,
                format!("has shape {:?}; {len} values are needed", t.shape),
            ));
        }
        Ok(Some(t.values.clone()))
    }

    /// The two statistics of `mode` for feature `key`, or None when the feature has none
    /// (LeRobot passes it through).
    fn pair(&self, key: &str, mode: &str, len: usize) -> Result<Option<StatPair>, ImportError> {
        let (lo, hi) = match mode {
            "MEAN_STD" => ("mean", "std"),
            "MIN_MAX" => ("min", "max"),
            "QUANTILES" => ("q01", "q99"),
            "QUANTILE10" => ("q10", "q90"),
            other => {
                return Err(ImportError::key(
                    &self.file,
                    key,
                    format!("is normalised with {other}, which is not supported"),
                ));
            }
        };
        match (self.stat(key, lo, len)?, self.stat(key, hi, len)?) {
            (Some(a), Some(b)) => Ok(Some((a, b))),
            // LeRobot passes a feature through only when it has no statistics at all; with
            // others but not these it refuses to run.
            (None, None) => {
                let prefix = format!("{key}.");
                let others: Vec<&str> = self
                    .stats
                    .keys()
                    .filter(|k| k.starts_with(&prefix))
                    .map(String::as_str)
                    .collect();
                if others.is_empty() {
                    Ok(None)
                } else {
                    Err(ImportError::key(
                        &self.file,
                        key,
                        format!(
                            "is normalised with {mode}, which needs `{key}.{lo}` and `{key}.{hi}`; the file has only {}",
                            others.join(", ")
                        ),
                    ))
                }
            }
            _ => Err(ImportError::key(
                &self.file,
                key,
                format!("has only one of `{key}.{lo}` and `{key}.{hi}`"),
            )),
        }
    }

    /// A state or action normaliser of `dim` values.
    fn vector(&self, key: &str, kind: &str, dim: usize) -> Result<LinearNormalizer, ImportError> {
        let mode = self.mode(kind);
        if mode == "IDENTITY" {
            return Ok(LinearNormalizer::identity(dim));
        }
        let Some((a, b)) = self.pair(key, mode, dim)? else {
            return Ok(LinearNormalizer::identity(dim));
        };
        let normalizer = if mode == "MEAN_STD" {
            LinearNormalizer::mean_std(key, &a, &b, self.eps)
        } else {
            LinearNormalizer::min_max(key, &a, &b, self.eps)
        };
        normalizer.map_err(|e| ImportError::key(&self.file, key, e.to_string()))
    }

    /// A camera's pixel affine, on our [-1, 1] pixels x, of LeRobot's normalisation of p = (x + 1) / 2.
    fn pixels(&self, key: &str) -> Result<PixelNorm, ImportError> {
        let mode = self.mode("VISUAL");
        let identity = PixelNorm::mean_std_of_unit_pixels([0.0; 3], [1.0; 3], 0.0);
        if mode == "IDENTITY" {
            return Ok(identity);
        }
        let Some((a, b)) = self.pair(key, mode, 3)? else {
            return Ok(identity);
        };
        let (a, b) = ([a[0], a[1], a[2]], [b[0], b[1], b[2]]);
        if mode == "MEAN_STD" {
            return Ok(PixelNorm::mean_std_of_unit_pixels(a, b, self.eps));
        }
        // 2 (p - lo) / d - 1 = (p - (lo + hi) / 2) / (d / 2): MEAN_STD's form.
        let half_range: [f32; 3] = std::array::from_fn(|c| {
            let d = b[c] - a[c];
            (if d == 0.0 { self.eps } else { d }) / 2.0
        });
        let centre: [f32; 3] = std::array::from_fn(|c| a[c] + half_range[c]);
        Ok(PixelNorm::mean_std_of_unit_pixels(centre, half_range, 0.0))
    }
}

/// Reads the pre- and post-processor of the policy in `dir`.
pub fn read(dir: &Path, translation: &Translation) -> Result<Normalization, ImportError> {
    let input = NormalizerStep::read(dir, PREPROCESSOR, "normalizer_processor")?;
    let output = NormalizerStep::read(dir, POSTPROCESSOR, "unnormalizer_processor")?;
    let config = &translation.config;
    Ok(Normalization {
        state: input.vector(&translation.state_key, "STATE", config.state_dim)?,
        action: output.vector(&translation.action_key, "ACTION", config.action_dim)?,
        pixels: translation
            .cameras
            .iter()
            .map(|key| input.pixels(key))
            .collect::<Result<_, _>>()?,
    })
}
