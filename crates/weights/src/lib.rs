//! Loading a PyTorch state dict (safetensors) into a burn module.
//!
//! Every model that reads public weights (the reference `ConditionalUnet1D`, torchvision ResNet18,
//! DINOv2) describes its checkpoint by regex rewrites from the checkpoint's keys to the module's
//! field paths, and the keys it deliberately leaves unused. Linear weights are transposed by
//! burn-store's PyTorch adapter. Every other key must be used and every parameter filled, or
//! loading fails with the keys named. Where a publisher stores tensors apart that a module holds
//! as one, or with other leading unit dimensions, [`Join`] and `squeeze` rewrite the checkpoint
//! first (see `rewrite`). Nothing here downloads.

mod rewrite;

use std::path::{Path, PathBuf};

pub use rewrite::Join;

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
    /// When some key starts with this prefix, only those keys are read, with the prefix cut
    /// (the image tower of a whole CLIP file: `visual.`). Before everything else.
    pub tower: Option<&'a str>,
    /// Tensors joined before the rewrites (their joined keys are renamed by `rules`).
    pub joins: &'a [Join<'a>],
    /// Regexes of checkpoint keys whose leading unit dimensions are dropped.
    pub squeeze: &'a [&'a str],
}

impl KeyMap<'static> {
    /// No rewrite, nothing ignored: the checkpoint's keys are the module's paths.
    pub const IDENTITY: Self = Self {
        rules: &[],
        ignored: &[],
        tower: None,
        joins: &[],
        squeeze: &[],
    };
}

#[derive(Debug, thiserror::Error)]
#[error("cannot load weights from {origin}: {reason}")]
pub struct WeightError {
    pub origin: String,
    pub reason: String,
}

/// The sha256 of a weights file, hex: what a checkpoint records of the file it started from.
pub fn file_sha256(path: &Path) -> Result<String, WeightError> {
    use sha2::{Digest, Sha256};
    let fail = |e: std::io::Error| WeightError {
        origin: path.display().to_string(),
        reason: format!("reading: {e}"),
    };
    let mut file = std::fs::File::open(path).map_err(fail)?;
    let mut hasher = Sha256::new();
    std::io::copy(&mut file, &mut hasher).map_err(fail)?;
    Ok(format!("{:x}", hasher.finalize()))
}

/// The keys of a checkpoint, sorted (to tell one publisher's layout from another's); reads only
/// the file's header.
pub fn checkpoint_keys(source: &WeightSource) -> Result<Vec<String>, WeightError> {
    let mut keys: Vec<String> = header(source)?.into_iter().map(|(k, _)| k).collect();
    keys.sort();
    Ok(keys)
}

/// The tensor entries of a safetensors header (name -> {dtype, shape, data_offsets}).
fn header(source: &WeightSource) -> Result<serde_json::Map<String, serde_json::Value>, WeightError> {
    use std::io::Read;
    let fail = |reason: String| WeightError {
        origin: source.origin(),
        reason,
    };
    let header = match source {
        WeightSource::File(path) => {
            let mut file = std::fs::File::open(path).map_err(|e| fail(format!("reading: {e}")))?;
            let mut len = [0u8; 8];
            file.read_exact(&mut len)
                .map_err(|e| fail(format!("not a safetensors file: {e}")))?;
            let mut header = vec![0u8; header_len(u64::from_le_bytes(len)).map_err(fail)?];
            file.read_exact(&mut header)
                .map_err(|e| fail(format!("not a safetensors file: {e}")))?;
            header
        }
        WeightSource::Bytes(bytes) => {
            let len = bytes
                .get(..8)
                .ok_or_else(|| fail("not a safetensors file: too short".into()))?;
            let n = header_len(u64::from_le_bytes(len.try_into().unwrap_or([0; 8]))).map_err(fail)?;
            bytes
                .get(8..8 + n)
                .ok_or_else(|| fail("not a safetensors file: header cut off".into()))?
                .to_vec()
        }
    };
    let mut header: serde_json::Map<String, serde_json::Value> =
        serde_json::from_slice(&header).map_err(|e| fail(format!("not a safetensors header: {e}")))?;
    header.remove("__metadata__");
    Ok(header)
}

/// Refuses a checkpoint with reduced-precision float tensors (F16, BF16, F8), naming the first:
/// burn would load them as they are and fail later, far from the file. (Integer buffers such as
/// BatchNorm's `num_batches_tracked` are left to the key map, which ignores them.)
fn require_f32(source: &WeightSource) -> Result<(), WeightError> {
    let entries = header(source)?;
    let other = entries.iter().find(|(_, entry)| {
        let dtype = entry.get("dtype").and_then(|d| d.as_str()).unwrap_or("");
        dtype == "F16" || dtype == "BF16" || dtype.starts_with("F8")
    });
    match other {
        None => Ok(()),
        Some((key, entry)) => Err(WeightError {
            origin: source.origin(),
            reason: format!(
                "`{key}` is {}; the models read float32 weights: save the file with float32 tensors \
                 (torch: `{{k: v.float() for k, v in state_dict.items()}}`)",
                entry
                    .get("dtype")
                    .and_then(|d| d.as_str())
                    .unwrap_or("of no dtype")
            ),
        }),
    }
}

fn describe(error: &burn::store::ApplyError) -> String {
    match error {
        burn::store::ApplyError::ShapeMismatch {
            path,
            expected,
            found,
        } => {
            format!(
                "`{path}` has shape {:?} in the checkpoint, {:?} in the model",
                found.as_slice(),
                expected.as_slice()
            )
        }
        other => other.to_string(),
    }
}

fn header_len(n: u64) -> Result<usize, String> {
    const MAX: u64 = 100 << 20;
    if n > MAX {
        return Err(format!("not a safetensors file: a header of {n} bytes"));
    }
    Ok(n as usize)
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
    require_f32(&source)?;
    let squeeze = keys
        .squeeze
        .iter()
        .map(|pattern| regex::Regex::new(pattern))
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| fail(format!("bad squeeze pattern: {e}")))?;
    let source = if keys.tower.is_none() && keys.joins.is_empty() && squeeze.is_empty() {
        source
    } else {
        let bytes = rewrite::source_bytes(&source).map_err(fail)?;
        WeightSource::Bytes(rewrite::rewrite(&bytes, keys.tower, keys.joins, &squeeze).map_err(fail)?)
    };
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
        // mismatches come back in `result.errors`, summarised below
        .validate(false);
    let result = module.load_from(&mut store).map_err(|e| fail(e.to_string()))?;
    if !result.errors.is_empty() {
        const SHOWN: usize = 4;
        let shown: Vec<String> = result.errors.iter().take(SHOWN).map(describe).collect();
        let more = result.errors.len().saturating_sub(SHOWN);
        let more = if more > 0 {
            format!("; and {more} more")
        } else {
            String::new()
        };
        return Err(fail(format!(
            "{} tensor(s) do not fit the model: {}{more}",
            result.errors.len(),
            shown.join("; ")
        )));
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
