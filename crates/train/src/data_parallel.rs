//! One training step's gradient computed on several threads (data parallelism on one device).
//!
//! burn's Flex backend keeps about one core busy on these small models, so the batch is split
//! into `workers` shards: each task loads its shard, runs the loss and its backward pass through
//! its own replica of the policy (the same weights as fresh autodiff leaves, so the graphs stay
//! apart), and the gradients are summed. Each shard's loss is weighted by its share of the batch,
//! so the sum is the gradient of the full batch's mean loss, as one thread would compute it.

use std::ops::Range;

use burn::module::{Module, ModuleMapper, Param};
use burn::optim::{GradientsAccumulator, GradientsParams};
use burn::prelude::*;
use rand::{RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use sp_policy::{DiffusionPolicy, PolicyError};

use crate::BatchSource;

/// The policy's weights as new autodiff leaves (same values, same parameter ids): backward on a
/// replica's loss touches only that replica's graph.
fn replica(policy: &DiffusionPolicy) -> DiffusionPolicy {
    struct FreshLeaves;
    impl ModuleMapper for FreshLeaves {
        fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
            param.map(|t| {
                if t.is_require_grad() {
                    t.detach().require_grad()
                } else {
                    t
                }
            })
        }
    }
    policy.clone().map(&mut FreshLeaves)
}

/// `len` rows split into `parts` contiguous ranges whose sizes differ by at most one.
pub fn shard_ranges(len: usize, parts: usize) -> Vec<Range<usize>> {
    let parts = parts.clamp(1, len.max(1));
    let (base, extra) = (len / parts, len % parts);
    let mut start = 0;
    (0..parts)
        .map(|p| {
            let end = start + base + usize::from(p < extra);
            let range = start..end;
            start = end;
            range
        })
        .collect()
}

/// Mean loss and its gradient for the windows at `indices`, over `workers` threads. Each shard
/// draws its crops and noise from its own stream, seeded from `rng`.
pub fn sharded_gradients(
    policy: &DiffusionPolicy,
    data: &dyn BatchSource,
    indices: &[usize],
    workers: usize,
    rng: &mut dyn RngCore,
) -> Result<(f32, GradientsParams), PolicyError> {
    let device = policy.device();
    let shards = shard_ranges(indices.len(), workers);
    let seeds: Vec<u64> = shards.iter().map(|_| rng.next_u64()).collect();
    let batch = indices.len() as f32;
    // The shards run as tasks of burn Flex's own rayon pool: the GEMMs they start are then
    // work-stolen by idle pool threads instead of queueing behind a blocked outside thread.
    let shard_gradients = |(range, seed): (&Range<usize>, u64)| {
        let (model, shard) = (replica(policy), &indices[range.clone()]);
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (obs, actions) = data.batch(shard, &device);
        let loss = model.loss(&obs, actions, &mut rng)? * (shard.len() as f32 / batch);
        let value = loss.clone().into_scalar::<f32>();
        Ok((value, GradientsParams::from_grads(loss.backward(), &model)))
    };
    let results: Vec<Result<(f32, GradientsParams), PolicyError>> =
        shards.par_iter().zip(seeds).map(shard_gradients).collect();
    let mut sum = GradientsAccumulator::<DiffusionPolicy>::new();
    let mut loss = 0.0;
    for result in results {
        let (value, grads) = result?;
        loss += value;
        sum.accumulate(policy, grads);
    }
    Ok((loss, sum.grads()))
}

#[cfg(test)]
mod tests {
    use super::shard_ranges;

    #[test]
    fn shards_cover_the_batch_in_near_equal_contiguous_parts() {
        assert_eq!(shard_ranges(32, 2), vec![0..16, 16..32]);
        assert_eq!(shard_ranges(7, 3), vec![0..3, 3..5, 5..7]);
        assert_eq!(shard_ranges(2, 8), vec![0..1, 1..2]);
        assert_eq!(shard_ranges(5, 0), vec![0..5]);
    }
}
