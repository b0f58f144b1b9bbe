//! `stereopolicy bench train-parts`: where a StereoPolicy-DP training step spends its time. Each
//! part of the step runs alone, forward and then backward, on inputs of the shapes the step gives
//! it; with `--pytorch PYTHON`, bench/policy_pytorch.py times the same parts (`parts` mode) in the
//! same run and each row gains the PyTorch column and the ratio.
//!
//! The parts, for B samples of To 2 stereo pairs (N = 2B pairs, 2N crops):
//! - ResNet18-GN backbone: 2N crops -> C2..C5, loss = the sum of all four stages;
//! - FPN: C2..C5 (leaves) -> the token level;
//! - Stereo Transformer: N left and N right token maps (leaves) -> (N, 128);
//! - UNet + loss: the global condition (a leaf) -> the epsilon MSE of one noised action chunk.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::bail;
use burn::prelude::*;
use burn::tensor::Distribution;
use serde_json::Value;
use sp_policy::PolicyPreset;
use sp_policy::encoder::{EncoderConfig, EncoderVariant};
use sp_vision::Fpn;

use crate::device::DeviceChoice;
use crate::setup::{TRAIN_ACTION_DIM as ACTION_DIM, serde_name};
use crate::train_step::bench_policy;
use crate::{Peer, peer};

/// What one `bench train-parts` run measures.
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct PartsSetup {
    pub preset: PolicyPreset,
    pub batch: usize,
    pub size: [usize; 2],
    pub repeats: usize,
    /// Threads of the compute pool (Flex's rayon pool here, torch's intra-op threads there).
    pub threads: usize,
    pub device: DeviceChoice,
}

/// (JSON key, row label, the part's loss from its prepared inputs).
type Part<'a> = (&'static str, &'static str, Box<dyn Fn() -> Tensor<1> + 'a>);

/// Median (forward, backward) milliseconds of `loss` over `repeats` runs after one warm-up.
fn time_part(repeats: usize, loss: &dyn Fn() -> Tensor<1>) -> [f64; 2] {
    let run = || {
        let start = Instant::now();
        let value = loss();
        let _ = value.clone().into_scalar::<f32>();
        let forward = start.elapsed();
        let _ = value.backward();
        let ms = |d: std::time::Duration| d.as_secs_f64() * 1e3;
        [ms(forward), ms(start.elapsed() - forward)]
    };
    run();
    let samples: Vec<[f64; 2]> = (0..repeats.max(1)).map(|_| run()).collect();
    [0, 1].map(|phase| crate::setup::median(samples.iter().map(|s| s[phase])))
}

/// Times every part; (key, label, [forward, backward] ms) in step order.
fn measure(setup: &PartsSetup) -> anyhow::Result<Vec<(&'static str, &'static str, [f64; 2])>> {
    let device = setup.device.device()?.autodiff();
    device.seed(0);
    let policy = bench_policy(setup.preset, EncoderVariant::Stereo, 1, setup.size);
    let EncoderConfig::Stereo(config) = policy.encoder.clone() else {
        bail!(
            "the stereo encoder of preset {} is not a stereo encoder",
            serde_name(&setup.preset)
        );
    };
    if config.dino.is_some() {
        bail!(
            "train-parts times the CNN encoder; the {} preset adds DINOv2 features",
            serde_name(&setup.preset)
        );
    }
    let pairs = setup.batch * policy.obs_steps;
    let [crop_h, crop_w] = config.images.crop_size;
    let backbone = config.backbone.init(&device);
    let fpn = Fpn::new(&config.backbone.stage_channels(), config.fpn_width, &device);
    let transformer = config.view_transformer(0).init(&device)?;
    let level = config.token_level.index();
    let unet = policy.unet_config().init(&device)?;

    // Each part's inputs are the previous part's outputs on these shapes, cut from the graph.
    let crops = Tensor::<4>::random(
        [2 * pairs, 3, crop_h, crop_w],
        Distribution::Uniform(-1.0, 1.0),
        &device,
    );
    let stages: Vec<Tensor<4>> = backbone
        .forward(crops.clone())
        .into_iter()
        .map(|s| s.detach().require_grad())
        .collect();
    let tokens = fpn.level(&stages, level).detach();
    let [_, d, th, tw] = tokens.dims();
    let left = tokens
        .clone()
        .slice([0..pairs, 0..d, 0..th, 0..tw])
        .require_grad();
    let right = tokens
        .slice([pairs..2 * pairs, 0..d, 0..th, 0..tw])
        .require_grad();
    // The C5 keypoints the readout is joined with (their spatial softmax is not timed).
    let points = (config.keypoints > 0).then(|| {
        Tensor::<2>::random(
            [pairs, 4 * config.keypoints],
            Distribution::Uniform(-1.0, 1.0),
            &device,
        )
        .require_grad()
    });
    let cond = Tensor::<2>::random(
        [setup.batch, policy.global_cond_dim()],
        Distribution::Normal(0.0, 1.0),
        &device,
    )
    .require_grad();
    let noisy = Tensor::<3>::random(
        [setup.batch, policy.horizon, ACTION_DIM],
        Distribution::Normal(0.0, 1.0),
        &device,
    );
    let noise = Tensor::<3>::random(
        [setup.batch, policy.horizon, ACTION_DIM],
        Distribution::Normal(0.0, 1.0),
        &device,
    );
    let timesteps = Tensor::<1>::from_floats(
        (0..setup.batch)
            .map(|i| (i * 37 % 100) as f32)
            .collect::<Vec<_>>()
            .as_slice(),
        &device,
    );

    let parts: Vec<Part> = vec![
        (
            "backbone",
            "ResNet18-GN backbone",
            Box::new(|| {
                let stages = backbone.forward(crops.clone());
                stages
                    .into_iter()
                    .map(|s| s.sum())
                    .reduce(|a, b| a + b)
                    .expect("four stages")
            }),
        ),
        (
            "fpn",
            "FPN (to the token level)",
            Box::new(|| fpn.level(&stages, level).sum()),
        ),
        (
            "transformer",
            "Stereo Transformer",
            Box::new(|| {
                transformer
                    .forward_with(left.clone(), right.clone(), points.clone())
                    .sum()
            }),
        ),
        (
            "unet",
            "UNet + loss",
            Box::new(|| {
                let prediction = unet.forward(noisy.clone(), timesteps.clone(), cond.clone());
                (prediction - noise.clone()).powi_scalar(2).mean()
            }),
        ),
    ];
    Ok(parts
        .iter()
        .map(|(key, label, loss)| (*key, *label, time_part(setup.repeats, loss.as_ref())))
        .collect())
}

pub fn run(setup: PartsSetup, peer: Option<&Peer>, json_out: Option<PathBuf>) -> anyhow::Result<()> {
    let context = crate::setup::RunContext::start();
    let PartsSetup {
        preset,
        batch,
        size,
        repeats,
        threads,
        device,
    } = setup;
    let reference = match peer {
        Some(peer) => {
            let mut args = peer::args([&"parts", &"--threads", &threads]);
            args.extend(peer::training_shape(
                &serde_name(&preset),
                batch,
                size,
                repeats,
                device.pytorch_device(),
            ));
            Some(peer.run(peer::POLICY_SCRIPT, &args)?)
        }
        None => None,
    };
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build()?;
    let rows = pool.install(|| measure(&setup))?;
    println!(
        "StereoPolicy-DP training step by part: batch {batch} x To 2 stereo pairs of {}x{}, encoder preset {}, UNet cpu-small, on {}, {threads} thread(s); median of {repeats}",
        size[0],
        size[1],
        serde_name(&preset),
        device.name()
    );
    let theirs = |key: &str, phase: &str| -> Option<f64> {
        reference
            .as_ref()
            .and_then(|py| py["parts_ms"][key][phase].as_f64())
    };
    match &reference {
        Some(py) => println!(
            "PyTorch {} with {} thread(s) in the same run; ratio = ours / PyTorch (below 1: we are faster)\n\
             | part | phase | ours ms | PyTorch ms | ratio |\n|---|---|---|---|---|",
            py["torch"], py["threads"]
        ),
        None => println!("| part | phase | ms |\n|---|---|---|"),
    }
    let mut total = [0.0f64; 2];
    let mut total_theirs = Some([0.0f64; 2]);
    for (key, label, [forward, backward]) in &rows {
        let both = theirs(key, "forward")
            .zip(theirs(key, "backward"))
            .map(|(f, b)| f + b);
        for (phase, ms, peer) in [
            ("forward", *forward, theirs(key, "forward")),
            ("backward", *backward, theirs(key, "backward")),
            ("forward + backward", forward + backward, both),
        ] {
            match peer {
                Some(t) => println!("| {label} | {phase} | {ms:.1} | {t:.1} | {:.2} |", ms / t),
                None => println!("| {label} | {phase} | {ms:.1} |"),
            }
        }
        total = [total[0] + forward, total[1] + backward];
        total_theirs = total_theirs
            .zip(theirs(key, "forward").zip(theirs(key, "backward")))
            .map(|(t, (f, b))| [t[0] + f, t[1] + b]);
    }
    let sum = total[0] + total[1];
    match total_theirs {
        Some([f, b]) => println!(
            "| all parts | forward + backward | {sum:.1} | {:.1} | {:.2} |",
            f + b,
            sum / (f + b)
        ),
        None => println!("| all parts | forward + backward | {sum:.1} |"),
    }
    if let Some(path) = json_out {
        let ours: serde_json::Map<String, Value> = rows
            .iter()
            .map(|(key, _, [forward, backward])| {
                (
                    key.to_string(),
                    serde_json::json!({"forward": forward, "backward": backward}),
                )
            })
            .collect();
        let report = serde_json::json!({"setup": setup, "burn": ours, "pytorch": reference});
        crate::setup::write_report(&path, &report, &context)?;
    }
    Ok(())
}
