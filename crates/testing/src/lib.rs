//! Test helpers shared by the crates' golden tests: reading the safetensors fixtures written by
//! `tools/golden/*.py`, building state dicts, comparing tensors. A dev-dependency only.
#![allow(clippy::unwrap_used, clippy::expect_used)] // helpers of tests: a failure is a failing test

use std::collections::HashMap;
use std::path::PathBuf;

use burn::prelude::*;
use safetensors::{Dtype, SafeTensors};

/// A fixture tensor, widened to f64.
#[derive(Debug, Clone)]
pub struct Array {
    pub shape: Vec<usize>,
    pub values: Vec<f64>,
}

impl Array {
    pub fn f32(&self) -> Vec<f32> {
        self.values.iter().map(|&v| v as f32).collect()
    }

    pub fn usize(&self) -> Vec<usize> {
        self.values.iter().map(|&v| v as usize).collect()
    }

    pub fn tensor<const D: usize>(&self, device: &Device) -> Tensor<D> {
        let shape: [usize; D] = self.shape.clone().try_into().expect("fixture rank");
        Tensor::from_data(TensorData::new(self.f32(), shape), device)
    }
}

/// `<crate>/tests/fixtures/<name>`; pass `env!("CARGO_MANIFEST_DIR")` as `crate_dir`.
pub fn fixture_path(crate_dir: &str, name: &str) -> PathBuf {
    PathBuf::from(crate_dir).join("tests/fixtures").join(name)
}

/// Every tensor of a fixture file, by name.
pub fn load(path: PathBuf) -> HashMap<String, Array> {
    let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("reading {}: {e}", path.display()));
    let file = SafeTensors::deserialize(&bytes).expect("valid safetensors");
    file.tensors()
        .into_iter()
        .map(|(name, view)| {
            let data = view.data();
            let values = match view.dtype() {
                Dtype::F32 => data
                    .chunks_exact(4)
                    .map(|c| f32::from_le_bytes(c.try_into().unwrap()) as f64)
                    .collect(),
                Dtype::I64 => data
                    .chunks_exact(8)
                    .map(|c| i64::from_le_bytes(c.try_into().unwrap()) as f64)
                    .collect(),
                Dtype::I8 => data.iter().map(|&b| b as i8 as f64).collect(),
                Dtype::U8 => data.iter().map(|&b| b as f64).collect(),
                other => panic!("unexpected dtype {other:?} for {name}"),
            };
            (
                name,
                Array {
                    shape: view.shape().to_vec(),
                    values,
                },
            )
        })
        .collect()
}

/// Values of a tensor as f32.
pub fn values<const D: usize>(tensor: Tensor<D>) -> Vec<f32> {
    tensor
        .into_data()
        .convert::<f32>()
        .try_to_vec::<f32>()
        .expect("f32 data")
}

/// Largest absolute difference between two equally long slices.
pub fn max_abs_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len(), "length mismatch");
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max)
}

/// The fixture tensors under `prefix` (prefix stripped), as a state dict.
pub fn state_dict(f: &HashMap<String, Array>, prefix: &str) -> Vec<(String, Vec<usize>, Vec<f32>)> {
    let mut out: Vec<_> = f
        .iter()
        .filter_map(|(name, a)| Some((name.strip_prefix(prefix)?.to_string(), a.shape.clone(), a.f32())))
        .collect();
    out.sort_by(|a, b| a.0.cmp(&b.0));
    out
}

/// A safetensors file of f32 tensors.
pub fn serialize_f32(tensors: &[(String, Vec<usize>, Vec<f32>)]) -> Vec<u8> {
    let bytes: Vec<(String, Vec<usize>, Vec<u8>)> = tensors
        .iter()
        .map(|(name, shape, values)| {
            (
                name.clone(),
                shape.clone(),
                values.iter().flat_map(|v| v.to_le_bytes()).collect(),
            )
        })
        .collect();
    let views: Vec<(String, safetensors::tensor::TensorView<'_>)> = bytes
        .iter()
        .map(|(name, shape, data)| {
            (
                name.clone(),
                safetensors::tensor::TensorView::new(Dtype::F32, shape.clone(), data).expect("view"),
            )
        })
        .collect();
    safetensors::serialize(views, None).expect("serialize")
}

/// The JSON object stored under `key` in a fixture's safetensors metadata.
pub fn metadata_json(path: PathBuf, key: &str) -> String {
    let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("reading {}: {e}", path.display()));
    let (_, meta) = SafeTensors::read_metadata(&bytes).expect("valid safetensors");
    meta.metadata()
        .as_ref()
        .and_then(|m| m.get(key).cloned())
        .unwrap_or_else(|| panic!("no metadata `{key}`"))
}

fn fnv1a(name: &str) -> u64 {
    name.bytes().fold(0xCBF2_9CE4_8422_2325u64, |h, b| {
        (h ^ b as u64).wrapping_mul(0x0100_0000_01B3)
    })
}

fn splitmix64(x: u64) -> u64 {
    let z = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    let z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The deterministic weights of `tools/golden/hash_weights.py`, bit for bit: 1-D `*weight` and
/// `*running_var` 1 + 0.2u, other 0-D and 1-D 0.1u, else u / sqrt(fan_in), with u in [-1, 1) from
/// splitmix64.
pub fn hash_weights(name: &str, shape: &[usize]) -> Vec<f32> {
    let n: usize = shape.iter().product();
    let seed = fnv1a(name);
    (0..n as u64)
        .map(|i| {
            let u = (splitmix64(seed ^ i) >> 40) as f64 / (1u64 << 24) as f64 * 2.0 - 1.0;
            let v = match shape.len() {
                1 if name.ends_with("weight") || name.ends_with("running_var") => 1.0 + 0.2 * u,
                0 | 1 => 0.1 * u,
                _ => u * (1.0 / (n / shape[0]) as f64).sqrt(),
            };
            v as f32
        })
        .collect()
}

/// Writes a safetensors state dict of [`hash_weights`] for every (name, shape) of a fixture's
/// `weights` metadata (the JSON object `{name: shape}`): a checkpoint too large to commit,
/// regenerated bit for bit.
pub fn write_hashed_state_dict(path: &std::path::Path, shapes_json: &str) {
    let shapes: std::collections::BTreeMap<String, Vec<usize>> =
        serde_json::from_str(shapes_json).expect("weights metadata");
    let dict: Vec<_> = shapes
        .iter()
        .map(|(k, shape)| (k.clone(), shape.clone(), hash_weights(k, shape)))
        .collect();
    std::fs::write(path, serialize_f32(&dict)).unwrap_or_else(|e| panic!("writing {}: {e}", path.display()));
}

/// A state dict with aliases and unhashed tensors written back (a Diffusion Policy export):
/// [`hash_weights`] for every `weights` entry of `expected`'s metadata, the same tensor under
/// each name of its `aliases` metadata (`{alias: original}`), and every tensor of `rest` (a
/// committed safetensors file) with its own dtype. Returns how many tensors were written.
pub fn write_hashed_export(path: &std::path::Path, expected: PathBuf, rest: PathBuf) -> usize {
    use std::collections::BTreeMap;
    let shapes: BTreeMap<String, Vec<usize>> =
        serde_json::from_str(&metadata_json(expected.clone(), "weights")).expect("weights metadata");
    let aliases: BTreeMap<String, String> =
        serde_json::from_str(&metadata_json(expected, "aliases")).expect("aliases metadata");
    let f32_bytes = |v: Vec<f32>| -> Vec<u8> { v.iter().flat_map(|x| x.to_le_bytes()).collect() };
    let mut tensors: Vec<(String, Dtype, Vec<usize>, Vec<u8>)> = shapes
        .iter()
        .map(|(k, shape)| {
            (
                k.clone(),
                Dtype::F32,
                shape.clone(),
                f32_bytes(hash_weights(k, shape)),
            )
        })
        .collect();
    for (alias, original) in &aliases {
        let shape = &shapes[original];
        tensors.push((
            alias.clone(),
            Dtype::F32,
            shape.clone(),
            f32_bytes(hash_weights(original, shape)),
        ));
    }
    let bytes = std::fs::read(&rest).unwrap_or_else(|e| panic!("reading {}: {e}", rest.display()));
    for (name, view) in SafeTensors::deserialize(&bytes)
        .expect("valid safetensors")
        .tensors()
    {
        tensors.push((name, view.dtype(), view.shape().to_vec(), view.data().to_vec()));
    }
    write_tensors(path, &tensors);
    tensors.len()
}

/// Writes (name, dtype, shape, little-endian bytes) tensors as a safetensors file.
pub fn write_tensors(path: &std::path::Path, tensors: &[(String, Dtype, Vec<usize>, Vec<u8>)]) {
    let views: Vec<(String, safetensors::tensor::TensorView<'_>)> = tensors
        .iter()
        .map(|(k, dtype, shape, data)| {
            (
                k.clone(),
                safetensors::tensor::TensorView::new(*dtype, shape.clone(), data).expect("view"),
            )
        })
        .collect();
    let bytes = safetensors::serialize(views, None).expect("serialize");
    std::fs::write(path, bytes).unwrap_or_else(|e| panic!("writing {}: {e}", path.display()));
}

/// Loads into `module` the hash weights (see [`hash_weights`]) of every tensor under `prefix`
/// named in the fixture's `weights` metadata (PyTorch names and shapes), with the prefix cut
/// and `rules` (regex pattern, replacement) mapping the rest to ours. Panics on any missing,
/// unused or mis-shaped tensor.
pub fn load_hashed_weights<M: burn::store::ModuleSnapshot>(
    module: &mut M,
    fixture: PathBuf,
    prefix: &str,
    rules: &[(&str, &str)],
) {
    use burn::store::{KeyRemapper, PyTorchToBurnAdapter, SafetensorsStore};
    let shapes: std::collections::BTreeMap<String, Vec<usize>> =
        serde_json::from_str(&metadata_json(fixture, "weights")).expect("weights metadata");
    let dict: Vec<_> = shapes
        .iter()
        .filter_map(|(k, shape)| {
            Some((
                k.strip_prefix(prefix)?.to_string(),
                shape.clone(),
                hash_weights(k, shape),
            ))
        })
        .collect();
    let remap = rules.iter().fold(KeyRemapper::new(), |r, (a, b)| {
        r.add_pattern(*a, *b).expect("valid pattern")
    });
    let mut store = SafetensorsStore::from_bytes(Some(serialize_f32(&dict)))
        .with_from_adapter(PyTorchToBurnAdapter)
        .remap(remap)
        .skip_enum_variants(true);
    let result = module.load_from(&mut store).expect("loads");
    assert!(result.errors.is_empty(), "{:?}", result.errors);
    assert!(
        result.missing.is_empty() && result.unused.is_empty(),
        "missing {:?} unused {:?}",
        result.missing,
        result.unused
    );
}
