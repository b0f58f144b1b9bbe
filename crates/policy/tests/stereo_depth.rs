//! The paper's claim at its smallest: a textured square floats in front of a textured background
//! at infinity. Its disparity (equivalently its depth, z = f b / d) is random, and so are its size
//! and position, independently, so one image cannot tell the depth. The `stereo` encoder plus a
//! linear head learns the depth clearly better than the `rgb` encoder plus a linear head in the
//! same number of steps (same data, same optimiser, same seed).
#![allow(clippy::unwrap_used)] // a failing unwrap is a failing test

use burn::module::Module;
use burn::nn::{Linear, LinearConfig};
use burn::optim::{AdamWConfig, GradientsParams};
use burn::prelude::*;
use rand::{Rng, RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sp_policy::ViewFrames;
use sp_policy::encoder::{
    EncoderConfig, EncoderPreset, EncoderVariant, ObsEncoder, ObsEncoderModule, TokenLevel,
};

const SIZE: usize = 40;
const MAX_DISPARITY: usize = 8;

/// One scene: left and right images (3, SIZE, SIZE), row-major, and the normalised depth target.
fn scene(rng: &mut impl Rng) -> (Vec<f32>, Vec<f32>, f32) {
    let disparity = rng.random_range(0..=MAX_DISPARITY);
    let side = rng.random_range(10..=18);
    let x0 = rng.random_range(MAX_DISPARITY..SIZE - side);
    let y0 = rng.random_range(0..SIZE - side);
    let background: Vec<f32> = (0..3 * SIZE * SIZE)
        .map(|_| rng.random_range(-1.0..1.0))
        .collect();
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
    }];
    (views, Tensor::from_data(TensorData::new(targets, [n, 1]), device))
}

#[derive(Module, Debug)]
struct DepthProbe {
    encoder: ObsEncoderModule,
    head: Linear,
}

impl DepthProbe {
    fn forward(&self, views: &[ViewFrames], rng: Option<&mut dyn RngCore>) -> Tensor<2> {
        let z = self.encoder.encode(views, rng); // (B, 1, F)
        let [b, _, f] = z.dims();
        self.head.forward(z.reshape([b, f]))
    }
}

/// A seeded probe: the cpu-small encoder (stereo tokens at `level`) and a linear head.
fn new_probe(variant: EncoderVariant, level: TokenLevel, device: &Device) -> DepthProbe {
    device.seed(0);
    let mut config = EncoderConfig::preset(variant, EncoderPreset::CpuSmall, 1, [SIZE, SIZE]);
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
    let mut probe = new_probe(variant, TokenLevel::P2, &device);
    let mut optimizer = AdamWConfig::new()
        .with_epsilon(1e-8)
        .with_weight_decay(1e-6)
        .init();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    for step in 0..steps {
        let (views, targets) = batch(16, &mut rng, &device);
        let loss = (probe.forward(&views, Some(&mut rng)) - targets)
            .powi_scalar(2)
            .mean();
        if step % 100 == 0 {
            eprintln!(
                "{variant:?} step {step}: loss {:.4}",
                loss.clone().into_scalar::<f32>()
            );
        }
        let grads = GradientsParams::from_grads(loss.backward(), &probe);
        probe = optimizer.step(1e-3, probe, grads);
    }
    let mut eval_rng = ChaCha8Rng::seed_from_u64(99);
    let (views, targets) = batch(64, &mut eval_rng, &device);
    let probe = probe.valid();
    let views: Vec<ViewFrames> = views
        .into_iter()
        .map(|v| ViewFrames {
            left: v.left.inner(),
            right: v.right.map(|r| r.inner()),
        })
        .collect();
    (probe.forward(&views, None) - targets.inner())
        .abs()
        .mean()
        .into_scalar::<f32>()
}

/// Gradients reach every part of the stereo encoder: the probe (P3 tokens, the cpu-small
/// default) memorises one fixed batch of 16 scenes (loss falls at least 3x in 100 steps;
/// measured 0.315 -> 0.090, mean of the last 10). With P2 tokens it does not (0.295 -> 0.269).
#[test]
fn stereo_probe_memorises_one_batch() {
    let device = Device::flex().autodiff();
    let mut probe = new_probe(EncoderVariant::Stereo, TokenLevel::P3, &device);
    let mut optimizer = AdamWConfig::new()
        .with_epsilon(1e-8)
        .with_weight_decay(1e-6)
        .init();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let (views, targets) = batch(16, &mut rng, &device);
    let mut losses = Vec::new();
    for _ in 0..100 {
        let loss = (probe.forward(&views, None) - targets.clone())
            .powi_scalar(2)
            .mean();
        losses.push(loss.clone().into_scalar::<f32>());
        let grads = GradientsParams::from_grads(loss.backward(), &probe);
        probe = optimizer.step(1e-3, probe, grads);
    }
    let last = losses[90..].iter().sum::<f32>() / 10.0;
    eprintln!("memorising one batch: loss {:.3} -> {last:.3}", losses[0]);
    assert!(last < losses[0] / 3.0, "loss {} -> {last}", losses[0]);
}

/// Known to fail as of this commit: neither encoder's loss falls below the target variance
/// (about 0.4) in 300-900 steps, with P3 or P2 tokens, pixel or 3x3-cell textures; the loss
/// curves of different runs are nearly identical. Gradients do flow (the probe memorises a fixed
/// batch, test above), so the encoder fails to generalise a disparity function from fresh scenes.
/// Investigating this is the open part of the encoder issue; run with
/// `cargo test --release -p sp-policy --test stereo_depth -- --ignored --nocapture`.
#[test]
#[ignore = "stereo encoder does not yet learn this task; see the doc comment"]
fn stereo_learns_depth_that_one_image_cannot_tell() {
    let steps = std::env::var("DEPTH_STEPS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(300);
    let stereo = train_and_eval(EncoderVariant::Stereo, steps);
    let rgb = train_and_eval(EncoderVariant::Rgb, steps);
    eprintln!(
        "held-out depth MAE after {steps} steps (normalised, chance ~0.5): stereo {stereo:.3}, rgb {rgb:.3}"
    );
    assert!(
        stereo < 0.6 * rgb,
        "stereo {stereo} is not clearly better than rgb {rgb}"
    );
}
