//! Features of a frozen network computed once per distinct input image: with augmentation off
//! (crop = image size), every epoch shows the ViT branch the same images, so their features are
//! kept (keyed by a hash of the image's values, so a changed image is a miss, never a stale hit)
//! and only unseen images go through the network. Exact: a hit returns what the network gave
//! for those very values. Kept in memory for the run, up to a budget; the network must not
//! change while the cache lives (a frozen ViT; loading weights starts a new cache).
//!
//! Between runs the entries can be kept in a file ([`FeatureCache::attach`], then
//! [`FeatureCache::persist`]; the format is [`super::feature_cache_file`]'s), which names the
//! network that computed them: a run on the same data and weights starts with every image an
//! earlier one saw.

use std::collections::HashMap;
use std::hash::{Hash, Hasher};
use std::path::PathBuf;
use std::sync::{Arc, Mutex};

use burn::prelude::*;

pub use super::feature_cache_file::{CacheFile, CacheFileError};
use super::feature_cache_file::{read_file, write_file};

#[derive(Debug)]
pub struct FeatureCache {
    entries: Mutex<Entries>,
    budget_bytes: usize,
    file: Mutex<Option<CacheFile>>,
}

/// A policy's cache that a later run can share, by the network that fills it.
#[derive(Debug, Clone)]
pub struct SharedFeatureCache {
    /// Which network of the policy (`view0-dino`, `view0-vit-trunk`).
    pub name: String,
    pub network: String,
    pub cache: Arc<FeatureCache>,
}

impl SharedFeatureCache {
    /// `cache` and `network` when both exist (a ViT from a file, with a cache).
    pub(super) fn of(
        name: String,
        cache: Option<&Arc<FeatureCache>>,
        network: Option<&String>,
    ) -> Option<Self> {
        Some(Self {
            name,
            cache: cache?.clone(),
            network: network?.clone(),
        })
    }

    /// Its file in `dir`: the name and a hash of the network (other weights, another file).
    pub fn file_in(&self, dir: &std::path::Path) -> CacheFile {
        // FNV-1a: stable across builds, unlike std's hasher
        let hash = self.network.bytes().fold(0xcbf2_9ce4_8422_2325_u64, |h, b| {
            (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
        });
        CacheFile {
            path: dir.join(format!("{}-{hash:016x}.features", self.name)),
            network: self.network.clone(),
        }
    }
}

#[derive(Debug, Default)]
pub(super) struct Entries {
    /// image hash -> (C, gh, gw) features, row-major
    pub features: HashMap<u64, Vec<f32>>,
    /// (C, gh, gw) of every entry (one network, one input size)
    pub shape: Option<[usize; 3]>,
    pub bytes: usize,
    hits: u64,
    misses: u64,
    /// Entries were added since the attached file was last read or written.
    dirty: bool,
}

impl Entries {
    /// Keeps `features` under `key` while `budget` bytes last; false when it did not fit.
    fn insert(&mut self, key: u64, features: Vec<f32>, budget: usize) -> bool {
        let bytes = std::mem::size_of_val(features.as_slice());
        if self.bytes + bytes > budget {
            return false;
        }
        if let std::collections::hash_map::Entry::Vacant(slot) = self.features.entry(key) {
            slot.insert(features);
            self.bytes += bytes;
            self.dirty = true;
        }
        true
    }
}

/// The key of an image's values.
pub(super) fn image_hash(values: &[f32]) -> u64 {
    let mut hasher = std::collections::hash_map::DefaultHasher::new();
    values.len().hash(&mut hasher);
    for v in values {
        v.to_bits().hash(&mut hasher);
    }
    hasher.finish()
}

impl FeatureCache {
    pub fn new(budget_mib: usize) -> Self {
        Self {
            entries: Mutex::new(Entries::default()),
            budget_bytes: budget_mib << 20,
            file: Mutex::new(None),
        }
    }

    fn entries(&self) -> std::sync::MutexGuard<'_, Entries> {
        self.entries.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Reads the entries `file` holds (as many as the budget takes) and keeps it as the place
    /// [`Self::persist`] writes to. A missing file is an empty one; a file of another network
    /// or hasher, or a damaged one, is an error that says why (the cache then starts empty, and
    /// the next persist replaces the file). Returns how many entries were read.
    pub fn attach(&self, file: CacheFile) -> Result<usize, CacheFileError> {
        let read = if file.path.exists() {
            read_file(&file, self.budget_bytes)
        } else {
            Ok((None, Vec::new()))
        };
        *self.file.lock().unwrap_or_else(|p| p.into_inner()) = Some(file);
        let (shape, read) = read?;
        let mut e = self.entries();
        if e.shape.is_some() && shape.is_some() && e.shape != shape {
            return Err(CacheFileError {
                path: self.attached_path(),
                reason: format!("features of shape {shape:?}, this network's are {:?}", e.shape),
            });
        }
        e.shape = e.shape.or(shape);
        let (before, was_dirty) = (e.features.len(), e.dirty);
        for (key, features) in read {
            if !e.insert(key, features, self.budget_bytes) {
                break;
            }
        }
        // what came from the file is in it
        e.dirty = was_dirty;
        Ok(e.features.len() - before)
    }

    fn attached_path(&self) -> PathBuf {
        let file = self.file.lock().unwrap_or_else(|p| p.into_inner());
        file.as_ref().map(|f| f.path.clone()).unwrap_or_default()
    }

    /// Writes the entries to the attached file (atomically) when it lacks some of them; returns
    /// the file and how many it now holds, or None when nothing was written.
    pub fn persist(&self) -> Result<Option<(PathBuf, usize)>, sp_io::WriteError> {
        let Some(file) = self.file.lock().unwrap_or_else(|p| p.into_inner()).clone() else {
            return Ok(None);
        };
        let mut e = self.entries();
        if !e.dirty {
            return Ok(None);
        }
        let Some(shape) = e.shape else {
            return Ok(None);
        };
        write_file(&file, shape, &e.features)?;
        e.dirty = false;
        Ok(Some((file.path, e.features.len())))
    }

    /// (hits, misses) so far.
    pub fn counts(&self) -> (u64, u64) {
        let e = self.entries();
        (e.hits, e.misses)
    }

    /// images (N, 3, h, w) -> features (N, C, gh, gw): cached ones looked up, the others
    /// computed together by `compute` ((M, 3, h, w) -> (M, C, gh, gw)) and kept while the budget
    /// lasts.
    pub fn features(&self, images: Tensor<4>, compute: impl Fn(Tensor<4>) -> Tensor<4>) -> Tensor<4> {
        let device = images.device();
        let [n, c, h, w] = images.dims();
        let values = images
            .clone()
            .into_data()
            .try_to_vec::<f32>()
            .unwrap_or_else(|e| unreachable!("f32 images: {e:?}"));
        let per_image = c * h * w;
        let keys: Vec<u64> = values.chunks(per_image).map(image_hash).collect();
        let (mut found, mut shape): (Vec<Option<Vec<f32>>>, _) = {
            let mut e = self.entries();
            let found: Vec<_> = keys.iter().map(|k| e.features.get(k).cloned()).collect();
            let hits = found.iter().filter(|f| f.is_some()).count() as u64;
            e.hits += hits;
            e.misses += n as u64 - hits;
            (found, e.shape)
        };
        let missing: Vec<usize> = (0..n).filter(|&i| found[i].is_none()).collect();
        if !missing.is_empty() {
            // the unseen images, in order, through the network at once
            let index = Tensor::<1, Int>::from_data(
                TensorData::new(
                    missing.iter().map(|&i| i as i64).collect::<Vec<_>>(),
                    [missing.len()],
                ),
                &device,
            );
            let computed = compute(images.clone().select(0, index));
            let [_, fc, gh, gw] = computed.dims();
            let computed = computed
                .into_data()
                .try_to_vec::<f32>()
                .unwrap_or_else(|e| unreachable!("f32 features: {e:?}"));
            let mut e = self.entries();
            if e.shape.is_some_and(|s| s != [fc, gh, gw]) {
                // entries of another shape (a file from before the network changed): dropped,
                // and this batch computed whole
                *e = Entries {
                    hits: e.hits,
                    misses: e.misses,
                    dirty: true,
                    ..Entries::default()
                };
                drop(e);
                return self.features(images, compute);
            }
            e.shape = Some([fc, gh, gw]);
            shape = e.shape;
            for (chunk, &i) in computed.chunks(fc * gh * gw).zip(&missing) {
                e.insert(keys[i], chunk.to_vec(), self.budget_bytes);
                found[i] = Some(chunk.to_vec());
            }
        }
        let [fc, gh, gw] = shape.unwrap_or_else(|| unreachable!("a hit implies a stored shape"));
        let features: Vec<f32> = found.into_iter().flatten().flatten().collect();
        Tensor::from_data(TensorData::new(features, [n, fc, gh, gw]), &device)
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)] // a failing unwrap is a failing test
    use std::cell::Cell;

    use super::*;

    /// Four distinct 3 x 2 x 2 images.
    fn images() -> Tensor<4> {
        let values: Vec<f32> = (0..48).map(|i| i as f32 / 48.0).collect();
        Tensor::from_data(TensorData::new(values, [4, 3, 2, 2]), &Device::flex())
    }

    /// (N, 3, 2, 2) -> (N, 2, 1, 1): a stand-in for the network.
    fn network(x: Tensor<4>) -> Tensor<4> {
        let n = x.dims()[0];
        x.slice([0..n, 0..2, 0..1, 0..1]) * 2.0
    }

    fn values(t: Tensor<4>) -> Vec<f32> {
        t.into_data().try_to_vec::<f32>().unwrap()
    }

    /// What one run computed, a later run with the same network reads back from the file and
    /// never computes again; a file of another network, a damaged one or something else is
    /// refused with the file and the reason, and leaves the cache empty.
    #[test]
    fn entries_persist_for_the_same_network_only() {
        let dir = std::env::temp_dir().join(format!("sp-feature-cache-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let file = CacheFile {
            path: dir.join("view0.features"),
            network: "vit sha256 abc, 224 px, taps [12]".into(),
        };
        let first = FeatureCache::new(1);
        assert_eq!(first.attach(file.clone()).unwrap(), 0, "no file yet");
        let computed = values(first.features(images(), network));
        assert_eq!(first.persist().unwrap(), Some((file.path.clone(), 4)));
        assert_eq!(first.persist().unwrap(), None, "nothing new to write");

        let second = FeatureCache::new(1);
        assert_eq!(second.attach(file.clone()).unwrap(), 4);
        let calls = Cell::new(0);
        let read = second.features(images(), |x| {
            calls.set(calls.get() + 1);
            network(x)
        });
        assert_eq!(calls.get(), 0, "every image came from the file");
        assert_eq!(values(read), computed);
        assert_eq!(second.counts(), (4, 0));

        let refused = |file: CacheFile| {
            let cache = FeatureCache::new(1);
            let err = cache.attach(file.clone()).unwrap_err().to_string();
            assert!(err.contains(&file.path.display().to_string()), "{err}");
            assert_eq!(cache.counts(), (0, 0));
            drop(cache.features(images(), network));
            assert_eq!(cache.counts(), (0, 4), "an empty cache: {err}");
            err
        };
        let other = CacheFile {
            network: "another vit".into(),
            ..file.clone()
        };
        assert!(refused(other).contains("computed by another network"));
        let bytes = std::fs::read(&file.path).unwrap();
        std::fs::write(&file.path, &bytes[..bytes.len() - 3]).unwrap();
        assert!(refused(file.clone()).contains("where 4 entries of shape [2, 1, 1] take"));
        std::fs::write(&file.path, b"a file of something else").unwrap();
        assert!(refused(file.clone()).contains("not a feature cache"));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
