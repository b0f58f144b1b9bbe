//! The file a [`super::feature_cache::FeatureCache`] keeps between runs. Little-endian:
//!
//! | field | bytes |
//! |---|---|
//! | `SPFEATS1` | 8 |
//! | probe key: the hash of a fixed image (a file written under another hasher is never read) | 8 |
//! | length L of the network's description, then its UTF-8 (at most 64 KiB) | 4 + L |
//! | feature shape C, gh, gw | 3 x 4 |
//! | entry count N | 8 |
//! | N entries, ordered by key: the image's key, then C x gh x gw f32 | N x (8 + 4 C gh gw) |
//!
//! The file's length must be exactly what its header says, so a truncated or padded file is
//! refused before any entry is read.

use std::collections::HashMap;
use std::io::Read;
use std::path::PathBuf;

use super::feature_cache::image_hash;

const MAGIC: &[u8; 8] = b"SPFEATS1";
const MAX_DESCRIPTION: usize = 64 << 10;

/// Where a cache keeps its entries between runs, and the network that computed them.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CacheFile {
    pub path: PathBuf,
    /// What computed the features: the file is read only when it names the same network.
    pub network: String,
}

/// A cache file that could not be read: the cache starts empty (and the file is rewritten).
#[derive(Debug, thiserror::Error)]
#[error("feature cache {path}: {reason}")]
pub struct CacheFileError {
    pub path: PathBuf,
    pub reason: String,
}

/// The key of a fixed image.
fn probe_key() -> u64 {
    image_hash(&[0.0, 0.5, -1.0, 1.0])
}

/// The shape of a file's entries (None when it has none) and the entries.
pub(super) type FileEntries = (Option<[usize; 3]>, Vec<(u64, Vec<f32>)>);

/// Writes `features` (each of `shape`) as `file`, atomically.
pub(super) fn write_file(
    file: &CacheFile,
    [c, gh, gw]: [usize; 3],
    features: &HashMap<u64, Vec<f32>>,
) -> Result<(), sp_io::WriteError> {
    let mut keys: Vec<u64> = features.keys().copied().collect();
    keys.sort_unstable();
    sp_io::write_file_atomically(&file.path, |w| {
        w.write_all(MAGIC)?;
        w.write_all(&probe_key().to_le_bytes())?;
        w.write_all(&(file.network.len() as u32).to_le_bytes())?;
        w.write_all(file.network.as_bytes())?;
        for d in [c, gh, gw] {
            w.write_all(&(d as u32).to_le_bytes())?;
        }
        w.write_all(&(keys.len() as u64).to_le_bytes())?;
        let mut entry = Vec::with_capacity(8 + 4 * c * gh * gw);
        for key in keys {
            entry.clear();
            entry.extend_from_slice(&key.to_le_bytes());
            for v in &features[&key] {
                entry.extend_from_slice(&v.to_le_bytes());
            }
            w.write_all(&entry)?;
        }
        Ok(())
    })
}

/// Reads a cache file field by field; every failure names the file and the field.
struct FileReader<'a> {
    file: &'a CacheFile,
    reader: std::io::BufReader<std::fs::File>,
}

impl FileReader<'_> {
    fn fail(&self, reason: String) -> CacheFileError {
        CacheFileError {
            path: self.file.path.clone(),
            reason,
        }
    }

    fn bytes(&mut self, n: usize, what: &str) -> Result<Vec<u8>, CacheFileError> {
        let mut buffer = vec![0u8; n];
        match self.reader.read_exact(&mut buffer) {
            Ok(()) => Ok(buffer),
            Err(e) => Err(self.fail(format!("truncated at {what} ({e})"))),
        }
    }

    fn u32(&mut self, what: &str) -> Result<usize, CacheFileError> {
        let b = self.bytes(4, what)?;
        Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as usize)
    }

    fn u64(&mut self, what: &str) -> Result<u64, CacheFileError> {
        let b = self.bytes(8, what)?;
        Ok(u64::from_le_bytes(std::array::from_fn(|i| b[i])))
    }
}

/// The shape and entries of a cache file written for `file.network`, as many entries as
/// `budget_bytes` of features hold.
pub(super) fn read_file(file: &CacheFile, budget_bytes: usize) -> Result<FileEntries, CacheFileError> {
    let fail = |reason: String| CacheFileError {
        path: file.path.clone(),
        reason,
    };
    let handle = std::fs::File::open(&file.path).map_err(|e| fail(e.to_string()))?;
    let length = handle.metadata().map_err(|e| fail(e.to_string()))?.len();
    let mut r = FileReader {
        file,
        reader: std::io::BufReader::new(handle),
    };
    let not_a_cache = || fail("not a feature cache (no SPFEATS1 header)".into());
    if length < 8 || r.bytes(8, "the header")? != MAGIC {
        return Err(not_a_cache());
    }
    if r.u64("the probe key")? != probe_key() {
        return Err(r.fail("written under another image hasher".into()));
    }
    let described = r.u32("the network's description")?;
    if described > MAX_DESCRIPTION {
        return Err(r.fail(format!("a network description of {described} bytes")));
    }
    let network = String::from_utf8_lossy(&r.bytes(described, "the network's description")?).into_owned();
    if network != file.network {
        return Err(r.fail(format!(
            "computed by another network ({network}), not by {}",
            file.network
        )));
    }
    let shape = [r.u32("the shape")?, r.u32("the shape")?, r.u32("the shape")?];
    let count = r.u64("the entry count")?;
    let per_entry = shape.iter().try_fold(4u64, |n, &d| n.checked_mul(d as u64));
    let header = 8 + 8 + 4 + described as u64 + 12 + 8;
    let expected = per_entry
        .and_then(|p| p.checked_add(8))
        .and_then(|p| p.checked_mul(count))
        .and_then(|p| p.checked_add(header));
    if expected != Some(length) {
        return Err(r.fail(format!(
            "{length} bytes, where {count} entries of shape {shape:?} take {}",
            expected.map_or("more than 2^64".into(), |e| e.to_string())
        )));
    }
    let values_per_entry = shape.iter().product::<usize>();
    let fits = budget_bytes / (4 * values_per_entry).max(1);
    let mut entries = Vec::new();
    for i in 0..(count as usize).min(fits) {
        let what = format!("entry {i} of {count}");
        let key = r.u64(&what)?;
        let values = r
            .bytes(4 * values_per_entry, &what)?
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect();
        entries.push((key, values));
    }
    Ok(((count > 0).then_some(shape), entries))
}
