//! Data-parallel gradients are the single-thread ones: a batch split over two concurrent
//! workers gives, parameter for parameter, the share-weighted sum of the gradients each shard
//! gets alone on one thread with the same random stream. Replicas whose autodiff graphs touched
//! each other, a wrong weighting or a lost shard all fail it.
#![allow(clippy::unwrap_used)] // a failing unwrap is a failing test

use burn::module::{Module, ModuleVisitor, Param};
use burn::optim::GradientsParams;
use burn::prelude::*;
use rand::{RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sp_policy::{DiffusionPolicy, LinearNormalizer, TrainingConfig};
use sp_train::SyntheticTrajectories;
use sp_train::data_parallel::sharded_gradients;
use sp_train::synthetic::{ACTION_DIM, OBS_DIM, policy_config};

/// An RNG whose every draw is `seed`: hands a shard the seed the sharded run drew for it.
struct Fixed(u64);

impl RngCore for Fixed {
    fn next_u32(&mut self) -> u32 {
        self.0 as u32
    }
    fn next_u64(&mut self) -> u64 {
        self.0
    }
    fn fill_bytes(&mut self, dest: &mut [u8]) {
        dest.fill(0);
    }
}

/// Every parameter's gradient, flattened in visiting order.
fn flat(grads: &GradientsParams, policy: &DiffusionPolicy) -> Vec<f32> {
    struct Flatten<'a>(&'a GradientsParams, Vec<f32>);
    impl ModuleVisitor for Flatten<'_> {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            let grad = self.0.get::<D>(param.id).unwrap();
            self.1.extend(grad.into_data().try_to_vec::<f32>().unwrap());
        }
    }
    let mut visitor = Flatten(grads, Vec::new());
    policy.visit(&mut visitor);
    visitor.1
}

#[test]
fn two_workers_sum_the_share_weighted_gradients_of_their_shards() {
    let device = Device::flex().autodiff();
    device.seed(3);
    let data = SyntheticTrajectories::generate(2, 24, 2, 16, 5);
    let config = policy_config(vec![16, 32], TrainingConfig::diffusion_policy());
    let policy = DiffusionPolicy::new(
        config,
        LinearNormalizer::identity(OBS_DIM),
        LinearNormalizer::identity(ACTION_DIM),
        &device,
    )
    .unwrap();
    let indices = [3, 17, 5, 9, 0, 21, 11];

    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let (loss, grads) = sharded_gradients(&policy, &data, &indices, 2, &mut rng).unwrap();
    let mut seeds = ChaCha8Rng::seed_from_u64(9);
    let (first_seed, second_seed) = (seeds.next_u64(), seeds.next_u64());

    // Shards of 4 and 3 windows, each alone on this thread.
    let (first_loss, first) =
        sharded_gradients(&policy, &data, &indices[..4], 1, &mut Fixed(first_seed)).unwrap();
    let (second_loss, second) =
        sharded_gradients(&policy, &data, &indices[4..], 1, &mut Fixed(second_seed)).unwrap();
    let (w1, w2) = (4.0 / 7.0, 3.0 / 7.0);
    assert!(
        (loss - (w1 * first_loss + w2 * second_loss)).abs() < 1e-6,
        "loss {loss} vs {first_loss}, {second_loss}"
    );
    let (got, a, b) = (
        flat(&grads, &policy),
        flat(&first, &policy),
        flat(&second, &policy),
    );
    assert_eq!(got.len(), a.len());
    let scale = got.iter().fold(0.0f32, |m, g| m.max(g.abs()));
    assert!(scale > 0.0, "all gradients are zero");
    for (i, ((g, a), b)) in got.iter().zip(&a).zip(&b).enumerate() {
        let expected = w1 * a + w2 * b;
        assert!(
            (g - expected).abs() <= 1e-5 * scale,
            "gradient {i}: {g} vs {expected}"
        );
    }
}
