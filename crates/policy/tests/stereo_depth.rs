//! The paper's claim at its smallest: a textured square floats in front of a uniform background.
//! Its disparity (equivalently its depth, z = f b / d) is random, and so are its size and
//! position, independently, so one image cannot tell the depth. The `stereo` encoder plus a
//! linear head learns the depth clearly better than the `rgb` encoder plus a linear head in the
//! same number of steps (same data, same optimiser, same seed).
#![allow(clippy::unwrap_used)] // a failing unwrap is a failing test

use burn::module::Module;
use burn::nn::{Linear, LinearConfig};
use burn::optim::{AdamWConfig, GradientsParams};
use burn::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sp_policy::ViewFrames;
use sp_policy::encoder::{
    Crop, EncoderConfig, EncoderVariant, ImageConfig, ObsEncoder, ObsEncoderModule, TokenLevel,
};

const SIZE: usize = 40;
const MAX_DISPARITY: usize = 12;
/// AdamW's learning rate: at 1e-3 neither encoder learns.
const LR: f64 = 3e-4;

/// One scene: left and right images (3, SIZE, SIZE), row-major, and the normalised depth target.
fn scene(rng: &mut impl Rng) -> (Vec<f32>, Vec<f32>, f32) {
    let disparity = rng.random_range(0..=MAX_DISPARITY);
    let side = rng.random_range(8..=14);
    let x0 = rng.random_range(MAX_DISPARITY..SIZE - side);
    let y0 = rng.random_range(0..SIZE - side);
    let background = vec![0.0; 3 * SIZE * SIZE];
    // Texture in 3x3-pixel cells: fine enough to match, coarse enough to survive the stride.
    let cells: Vec<f32> = (0..3 * side * side)
        .map(|_| rng.random_range(-1.0..1.0))
        .collect();
    let texture: Vec<f32> = (0..3 * side * side)
        .map(|i| {
            let (c, y, x) = (i / (side * side), (i / side) % side, i % side);
            cells[(c * side + y / 3) * side + x / 3]
        })
        .collect();
    let draw = |shift: usize| {
        let mut image = background.clone();
        for c in 0..3 {
            for y in 0..side {
                for x in 0..side {
                    image[(c * SIZE + y0 + y) * SIZE + x0 - shift + x] = texture[(c * side + y) * side + x];
                }
            }
        }
        image
    };
    // Depth grows as disparity shrinks; the target is disparity mapped to [-1, 1].
    let target = disparity as f32 / MAX_DISPARITY as f32 * 2.0 - 1.0;
    (draw(0), draw(disparity), target)
}

/// views (1 view, To = 1) and targets (B, 1) of `n` scenes.
fn batch(n: usize, rng: &mut impl Rng, device: &Device) -> (Vec<ViewFrames>, Tensor<2>) {
    let (mut left, mut right, mut targets) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..n {
        let (l, r, t) = scene(rng);
        left.extend(l);
        right.extend(r);
        targets.push(t);
    }
    let image = |v: Vec<f32>| Tensor::<5>::from_data(TensorData::new(v, [n, 1, 3, SIZE, SIZE]), device);
    let views = vec![ViewFrames {
        left: image(left),
        right: Some(image(right)),
        depth: None,
    }];
    (views, Tensor::from_data(TensorData::new(targets, [n, 1]), device))
}

#[derive(Module, Debug)]
struct DepthProbe {
    encoder: ObsEncoderModule,
    head: Linear,
}

impl DepthProbe {
    fn forward(&self, views: &[ViewFrames], mut crop: Crop<'_>) -> Tensor<2> {
        let z = self.encoder.encode(views, &mut crop); // (B, 1, F)
        let [b, _, f] = z.dims();
        self.head.forward(z.reshape([b, f]))
    }
}

/// A seeded probe: the cpu-small encoder (stereo tokens at `level`) and a linear head.
fn new_probe(variant: EncoderVariant, level: TokenLevel, device: &Device) -> DepthProbe {
    device.seed(0);
    let mut config = EncoderConfig::cpu_small(variant, ImageConfig::new(1, [SIZE, SIZE]));
    if let EncoderConfig::Stereo(c) = &mut config {
        c.token_level = level;
    }
    let encoder = ObsEncoderModule::new(&config, device).unwrap().unwrap();
    DepthProbe {
        encoder,
        head: LinearConfig::new(config.feature_dim(), 1).init(device),
    }
}

/// Mean absolute error on held-out scenes after `steps` of training.
fn train_and_eval(variant: EncoderVariant, steps: usize) -> f32 {
    let device = Device::flex().autodiff();
    let mut probe = new_probe(variant, TokenLevel::P3, &device);
    let mut optimizer = AdamWConfig::new()
        .with_epsilon(1e-8)
        .with_weight_decay(1e-6)
        .init();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    for step in 0..steps {
        let (views, targets) = batch(16, &mut rng, &device);
        let loss = (probe.forward(&views, Crop::Random(&mut rng)) - targets)
            .powi_scalar(2)
            .mean();
        if step % 100 == 0 {
            eprintln!(
                "{variant:?} step {step}: loss {:.4}",
                loss.clone().into_scalar::<f32>()
            );
        }
        let grads = GradientsParams::from_grads(loss.backward(), &probe);
        probe = optimizer.step(LR, probe, grads);
    }
    let mut eval_rng = ChaCha8Rng::seed_from_u64(99);
    let (views, targets) = batch(64, &mut eval_rng, &device);
    let probe = probe.valid();
    let views: Vec<ViewFrames> = views
        .into_iter()
        .map(|v| ViewFrames {
            left: v.left.inner(),
            right: v.right.map(|r| r.inner()),
            depth: v.depth.map(|d| d.inner()),
        })
        .collect();
    (probe.forward(&views, Crop::Center) - targets.inner())
        .abs()
        .mean()
        .into_scalar::<f32>()
}

/// Measured (200 steps, P3 tokens, lr 3e-4): see the closing note of the encoder issue. At lr 1e-3
/// neither encoder learns (the loss stays at the target variance), and on a background of
/// per-pixel noise (dense matching everywhere) the stereo encoder does not learn in 300 steps.
#[test]
fn stereo_learns_depth_that_one_image_cannot_tell() {
    let steps = std::env::var("DEPTH_STEPS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(200);
    let stereo = train_and_eval(EncoderVariant::Stereo, steps);
    let rgb = train_and_eval(EncoderVariant::Rgb, steps);
    eprintln!(
        "held-out depth MAE after {steps} steps (normalised, chance 0.5): stereo {stereo:.3}, rgb {rgb:.3}"
    );
    assert!(
        stereo < 0.6 * rgb && stereo < 0.25,
        "stereo {stereo} is not clearly better than rgb {rgb}"
    );
}
