//! Features of a frozen network computed once per distinct input image: with augmentation off
//! (crop = image size), every epoch shows the ViT branch the same images, so their features are
//! kept (keyed by a hash of the image's values, so a changed image is a miss, never a stale hit)
//! and only unseen images go through the network. Exact: a hit returns what the network gave
//! for those very values. Kept in memory for the run, up to a budget; the network must not
//! change while the cache lives (a frozen ViT; loading weights starts a new cache).

use std::collections::HashMap;
use std::hash::{Hash, Hasher};
use std::sync::Mutex;

use burn::prelude::*;

#[derive(Debug)]
pub struct FeatureCache {
    entries: Mutex<Entries>,
    budget_bytes: usize,
}

#[derive(Debug, Default)]
struct Entries {
    /// image hash -> (C, gh, gw) features, row-major
    features: HashMap<u64, Vec<f32>>,
    /// (C, gh, gw) of every entry (one network, one input size)
    shape: Option<[usize; 3]>,
    bytes: usize,
    hits: u64,
    misses: u64,
}

fn image_hash(values: &[f32]) -> u64 {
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
        }
    }

    /// (hits, misses) so far.
    pub fn counts(&self) -> (u64, u64) {
        let e = self.entries.lock().unwrap_or_else(|p| p.into_inner());
        (e.hits, e.misses)
    }

    /// images (N, 3, h, w) -> features (N, C, gh, gw): cached ones looked up, the others
    /// computed together by `compute` ((M, 3, h, w) -> (M, C, gh, gw)) and kept while the budget
    /// lasts.
    pub fn features(&self, images: Tensor<4>, compute: impl FnOnce(Tensor<4>) -> Tensor<4>) -> Tensor<4> {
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
            let mut e = self.entries.lock().unwrap_or_else(|p| p.into_inner());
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
            let computed = compute(images.select(0, index));
            let [_, fc, gh, gw] = computed.dims();
            let computed = computed
                .into_data()
                .try_to_vec::<f32>()
                .unwrap_or_else(|e| unreachable!("f32 features: {e:?}"));
            let mut e = self.entries.lock().unwrap_or_else(|p| p.into_inner());
            e.shape = Some([fc, gh, gw]);
            shape = e.shape;
            for (chunk, &i) in computed.chunks(fc * gh * gw).zip(&missing) {
                let bytes = std::mem::size_of_val(chunk);
                if e.bytes + bytes <= self.budget_bytes && !e.features.contains_key(&keys[i]) {
                    e.features.insert(keys[i], chunk.to_vec());
                    e.bytes += bytes;
                }
                found[i] = Some(chunk.to_vec());
            }
        }
        let [fc, gh, gw] = shape.unwrap_or_else(|| unreachable!("a hit implies a stored shape"));
        let features: Vec<f32> = found.into_iter().flatten().flatten().collect();
        Tensor::from_data(TensorData::new(features, [n, fc, gh, gw]), &device)
    }
}
