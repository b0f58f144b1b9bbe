//! The two uses of a noise-prediction network: the training loss and the reverse process.

use burn::prelude::*;
use rand::Rng;
use rand::RngCore;

use crate::ConditionalUnet1D;
use crate::scheduler::{NoiseScheduler, PredictionType, standard_normal};

/// Diffusion training loss: noise the clean chunk at a uniformly drawn timestep per sample,
/// predict the noise (or x0), MSE over all T x Da entries.
///
/// actions (B, T, Da) normalised; global_cond (B, G) -> scalar loss (1)
pub fn denoising_loss(
    unet: &ConditionalUnet1D,
    scheduler: &dyn NoiseScheduler,
    actions: Tensor<3>,
    global_cond: Tensor<2>,
    rng: &mut dyn RngCore,
) -> Tensor<1> {
    let device = actions.device();
    let dims = actions.dims();
    let num_train = scheduler.schedule().num_train_timesteps();
    let timesteps: Vec<usize> = (0..dims[0]).map(|_| rng.random_range(0..num_train)).collect();
    let noise = standard_normal(dims, &device, rng);
    let noisy = scheduler.add_noise(actions.clone(), noise.clone(), &timesteps);
    let t: Vec<f32> = timesteps.iter().map(|&t| t as f32).collect();
    let prediction = unet.forward(noisy, Tensor::from_floats(t.as_slice(), &device), global_cond);
    let target = match scheduler.prediction_type() {
        PredictionType::Epsilon => noise,
        PredictionType::Sample => actions,
    };
    (prediction - target).powi_scalar(2).mean()
}

/// Runs the reverse process from pure noise, with the observation half of FiLM computed once.
///
/// global_cond (B, G) -> normalised action chunk (B, T, Da)
pub fn sample_chunk(
    unet: &ConditionalUnet1D,
    scheduler: &dyn NoiseScheduler,
    global_cond: Tensor<2>,
    rng: &mut dyn RngCore,
) -> Tensor<3> {
    let device = global_cond.device();
    let [b, _] = global_cond.dims();
    let config = unet.config();
    let cache = unet.prepare_condition(global_cond);
    let mut x = standard_normal([b, config.horizon, config.action_dim], &device, rng);
    for &t in scheduler.timesteps() {
        let timesteps = Tensor::<1>::full([b], t as f32, &device);
        let model_output = unet.forward_cached(x.clone(), timesteps, &cache);
        x = scheduler.step(model_output, t, x, rng);
    }
    x
}
