//! Where training batches come from.

use burn::prelude::*;
use rand::{Rng, RngCore};
use sp_policy::ObsBatch;

/// Any dataset, sampled with the trainer's RNG. Shared by the data-parallel workers, so `Sync`.
pub trait BatchSource: Sync {
    /// Number of training windows.
    fn len(&self) -> usize;

    fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The windows at `indices`: observations and action chunks (B, T, Da) in data units.
    fn batch(&self, indices: &[usize], device: &Device) -> (ObsBatch, Tensor<3>);

    /// `size` window indices drawn uniformly with replacement.
    fn sample_indices(&self, size: usize, rng: &mut dyn RngCore) -> Vec<usize> {
        (0..size).map(|_| rng.random_range(0..self.len())).collect()
    }

    /// A batch of `size` windows drawn uniformly with replacement.
    fn sample_batch(&self, size: usize, rng: &mut dyn RngCore, device: &Device) -> (ObsBatch, Tensor<3>) {
        let indices = self.sample_indices(size, rng);
        self.batch(&indices, device)
    }
}
