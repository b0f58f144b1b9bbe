//! Loading a PyTorch state dict (safetensors) into a burn module.
//!
//! Every model that reads public weights (the reference `ConditionalUnet1D`, torchvision ResNet18,
//! DINOv2) describes its checkpoint by regex rewrites from the checkpoint's keys to the module's
//! field paths, and the keys it deliberately leaves unused. Linear weights are transposed by
//! burn-store's PyTorch adapter. Every other key must be used and every parameter filled, or
//! loading fails with the keys named. Nothing here downloads.

use std::path::{Path, PathBuf};

use burn::store::{KeyRemapper, ModuleSnapshot, PyTorchToBurnAdapter, SafetensorsStore};

/// Where weights come from.
#[derive(Debug, Clone)]
pub enum WeightSource {
    File(PathBuf),
    Bytes(Vec<u8>),
}

impl WeightSource {
    pub fn file(path: impl AsRef<Path>) -> Self {
        Self::File(path.as_ref().to_path_buf())
    }

    /// The file path, or `<bytes>`, for error messages.
    pub fn origin(&self) -> String {
        match self {
            Self::File(path) => path.display().to_string(),
            Self::Bytes(_) => "<bytes>".to_string(),
        }
    }
}

/// How a checkpoint's keys become a module's paths.
#[derive(Debug, Clone, Copy)]
pub struct KeyMap<'a> {
    /// (regex, replacement) rewrites, applied in order.
    pub rules: &'a [(&'a str, &'a str)],
    /// Regexes of checkpoint keys the module does not use (e.g. `num_batches_tracked`).
    pub ignored: &'a [&'a str],
}

#[derive(Debug, thiserror::Error)]
#[error("cannot load weights from {origin}: {reason}")]
pub struct WeightError {
    pub origin: String,
    pub reason: String,
}

/// Replaces every parameter of `module` with the checkpoint's (shapes checked).
pub fn load_pytorch_weights<M: ModuleSnapshot>(
    mut module: M,
    source: WeightSource,
    keys: KeyMap<'_>,
) -> Result<M, WeightError> {
    let origin = source.origin();
    let fail = |reason: String| WeightError {
        origin: origin.clone(),
        reason,
    };
    let remapper = keys
        .rules
        .iter()
        .try_fold(KeyRemapper::new(), |r, (from, to)| r.add_pattern(*from, *to))
        .map_err(|e| fail(format!("bad key rule: {e}")))?;
    let ignored = keys
        .ignored
        .iter()
        .map(|pattern| regex::Regex::new(pattern))
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| fail(format!("bad ignore pattern: {e}")))?;
    let store = match source {
        WeightSource::File(path) => SafetensorsStore::from_file(path),
        WeightSource::Bytes(bytes) => SafetensorsStore::from_bytes(Some(bytes)),
    };
    let mut store = store
        .with_from_adapter(PyTorchToBurnAdapter)
        .remap(remapper)
        // PyTorch keys have no enum variants: `encoder.cameras.0.backbone.bn1.weight` is our
        // `encoder.Rgb.cameras.0.backbone.bn1.Group.gamma`.
        .skip_enum_variants(true)
        .allow_partial(true)
        .validate(true);
    let result = module.load_from(&mut store).map_err(|e| fail(e.to_string()))?;
    if let Some(error) = result.errors.first() {
        return Err(fail(error.to_string()));
    }
    if !result.missing.is_empty() {
        let keys: Vec<&str> = result.missing.iter().map(|(path, _)| path.as_str()).collect();
        return Err(fail(format!("missing keys for {}", keys.join(", "))));
    }
    let unexpected: Vec<&str> = result
        .unused
        .iter()
        .map(String::as_str)
        .filter(|key| !ignored.iter().any(|re| re.is_match(key)))
        .collect();
    if !unexpected.is_empty() {
        return Err(fail(format!("unexpected keys {}", unexpected.join(", "))));
    }
    Ok(module)
}
