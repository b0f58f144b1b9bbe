//! The two uses of a noise-prediction network: the training loss and the reverse process.

use burn::prelude::*;
use rand::Rng;
use rand::RngCore;

use crate::scheduler::{NoiseScheduler, PredictionType, standard_normal};
use crate::{ConditionalUnet1D, DiffusionError};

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
    let initial = standard_normal([b, config.horizon, config.action_dim], &device, rng);
    reverse_process(unet, scheduler, global_cond, initial, |output, t, x| {
        scheduler.step(output, t, x, rng)
    })
}

/// [`sample_chunk`] for requests batched into one forward: row b of `global_cond` draws all its
/// noise from `rngs[b]` in the order `sample_chunk` draws it for a batch of one, so each row's
/// chunk is the one it would get alone (to float rounding) whatever else shares the batch.
///
/// global_cond (B, G), B RNGs -> normalised action chunks (B, T, Da)
pub fn sample_chunks_apart(
    unet: &ConditionalUnet1D,
    scheduler: &dyn NoiseScheduler,
    global_cond: Tensor<2>,
    rngs: &mut [&mut dyn RngCore],
) -> Tensor<3> {
    let device = global_cond.device();
    let [b, _] = global_cond.dims();
    assert_eq!(rngs.len(), b, "one RNG per row of the global condition");
    let config = unet.config();
    let row = [1, config.horizon, config.action_dim];
    // (B, T, Da) as B draws of (1, T, Da), one from each row's RNG.
    let mut per_row = || {
        let draws = rngs
            .iter_mut()
            .map(|rng| standard_normal(row, &device, &mut **rng))
            .collect();
        Tensor::cat(draws, 0)
    };
    let initial = per_row();
    reverse_process(unet, scheduler, global_cond, initial, |output, t, x| {
        scheduler.step_drawing(output, t, x, &mut |_| per_row())
    })
}

/// The noise of one sampling run, given instead of drawn: what a reference implementation
/// recorded (x_T and, for a sampler that adds noise, one tensor per inference timestep), so
/// that the same network gives the same chunk in both.
#[derive(Debug, Clone)]
pub struct GivenNoise {
    /// x_T (B, T, Da).
    pub initial: Tensor<3>,
    /// The noise added at each of the scheduler's timesteps, in their order, each (B, T, Da);
    /// empty for a deterministic sampler (DDIM with eta 0).
    pub steps: Vec<Tensor<3>>,
}

/// [`sample_chunk`] with the noise given. Refused when x_T's shape is not (B, T, Da) or when
/// the sampler adds noise and `steps` does not hold one tensor per timestep.
///
/// global_cond (B, G) -> normalised action chunk (B, T, Da)
pub fn sample_chunk_with_noise(
    unet: &ConditionalUnet1D,
    scheduler: &dyn NoiseScheduler,
    global_cond: Tensor<2>,
    noise: &GivenNoise,
) -> Result<Tensor<3>, DiffusionError> {
    let [b, _] = global_cond.dims();
    let config = unet.config();
    let expected = [b, config.horizon, config.action_dim];
    let shape_error = |name: String, found: [usize; 3]| DiffusionError::Shape {
        name,
        expected: expected.to_vec(),
        found: found.to_vec(),
    };
    if noise.initial.dims() != expected {
        return Err(shape_error(
            "initial noise x_T (B, T, Da)".into(),
            noise.initial.dims(),
        ));
    }
    let timesteps = scheduler.timesteps();
    // With no step noise given, the sampler must be deterministic (its std 0 at every step).
    let deterministic = || timesteps.iter().all(|&t| scheduler.noise_std(t) == 0.0);
    let count_ok = if noise.steps.is_empty() {
        deterministic()
    } else {
        noise.steps.len() == timesteps.len()
    };
    if !count_ok {
        return Err(DiffusionError::config(
            "noise.steps",
            format!(
                "holds {} tensors; this sampler adds noise at each of its {} timesteps",
                noise.steps.len(),
                timesteps.len()
            ),
        ));
    }
    if let Some((i, step)) = noise.steps.iter().enumerate().find(|(_, s)| s.dims() != expected) {
        return Err(shape_error(format!("noise.steps[{i}] (B, T, Da)"), step.dims()));
    }
    let mut steps = noise.steps.iter();
    Ok(reverse_process(
        unet,
        scheduler,
        global_cond,
        noise.initial.clone(),
        |output, t, x| match steps.next() {
            Some(step) => scheduler.step_with_noise(output, t, x, step.clone()),
            None => scheduler.step_mean(output, t, x).0,
        },
    ))
}

/// x_T -> x_0 over the scheduler's timesteps; `step` takes (network output, t, x_t) to x_{t-1}.
fn reverse_process(
    unet: &ConditionalUnet1D,
    scheduler: &dyn NoiseScheduler,
    global_cond: Tensor<2>,
    initial: Tensor<3>,
    mut step: impl FnMut(Tensor<3>, usize, Tensor<3>) -> Tensor<3>,
) -> Tensor<3> {
    let device = global_cond.device();
    let [b, _] = global_cond.dims();
    let cache = unet.prepare_condition(global_cond);
    let mut x = initial;
    for &t in scheduler.timesteps() {
        let timesteps = Tensor::<1>::full([b], t as f32, &device);
        let model_output = unet.forward_cached(x.clone(), timesteps, &cache);
        x = step(model_output, t, x);
    }
    x
}
