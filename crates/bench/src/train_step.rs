//! `stereopolicy bench train-step`: one optimisation step of the whole policy (loss, backward,
//! AdamW) per encoder variant, split into its three phases, with samples/s and the peak resident
//! memory of the step. With `--pytorch PYTHON`, bench/policy_pytorch.py builds the same policy
//! in a process of its own per variant, and the two sides' steps alternate (one of the peer's,
//! one of ours, then the other way round), so that load hits both alike; the table shows each
//! side's median step with its p10-p90 spread and the ratio of medians.
//!
//! With `--workers N` (N > 1) the step runs data-parallel as `train --workers N` does
//! (`sp_train::data_parallel`): forward and backward then overlap across the shards and are timed
//! as one phase.
//!
//! Setup: the preset's encoder on the cpu-small UNet (as the PyTorch peer builds it; the
//! paper's 255M-parameter UNet would time the optimizer, not the encoders), Ds 10, Da 10, To 2,
//! T 16, AdamW lr 1e-4, random images in [-1, 1].

use std::path::PathBuf;

use anyhow::bail;
use burn::optim::{AdamWConfig, GradientsParams};
use burn::prelude::*;
use burn::tensor::Distribution;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde_json::Value;
use sp_diffusion::UnetArchitecture;
use sp_policy::encoder::EncoderVariant;
use sp_policy::{ObsBatch, PolicyConfig, PolicyPreset, ViewFrames};
use sp_train::BatchSource;
use sp_train::data_parallel::sharded_gradients;

use crate::device::DeviceChoice;
use crate::memory::PeakRss;
use crate::peer::RoundPeer;
use crate::setup::{
    STATE_DIM, Spread, TRAIN_ACTION_DIM as ACTION_DIM, policy_config, random_observation, serde_name,
    untrained_policy,
};
use crate::{Peer, peer};

/// The policy whose step `bench train-step` and `train-parts` time: the preset's encoder of
/// `variant` on the cpu-small UNet (see the module doc).
pub fn bench_policy(
    preset: PolicyPreset,
    variant: EncoderVariant,
    views: usize,
    size: [usize; 2],
) -> PolicyConfig {
    PolicyConfig {
        unet: UnetArchitecture::cpu_small(),
        ..policy_config(preset, variant, views, size, ACTION_DIM)
    }
}

/// A step's phases, as the rows name them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    Forward,
    Backward,
    /// Forward and backward together: data-parallel shards overlap them.
    ForwardBackward,
    Optimizer,
    Step,
}

impl Phase {
    fn name(self) -> &'static str {
        match self {
            Self::Forward => "forward",
            Self::Backward => "backward",
            Self::ForwardBackward => "forward + backward",
            Self::Optimizer => "optimizer",
            Self::Step => "step",
        }
    }

    /// This phase's milliseconds in one step's (forward, backward, optimizer) sample.
    fn of(self, sample: &[f64; 3]) -> f64 {
        match self {
            Self::Forward => sample[0],
            Self::Backward => sample[1],
            Self::ForwardBackward => sample[0] + sample[1],
            Self::Optimizer => sample[2],
            Self::Step => sample.iter().sum(),
        }
    }
}

/// One fixed batch served as a dataset: `batch(indices)` picks its rows.
struct FixedBatch {
    obs: ObsBatch,
    actions: Tensor<3>,
}

impl BatchSource for FixedBatch {
    fn len(&self) -> usize {
        self.obs.batch_size()
    }

    fn batch(&self, indices: &[usize], device: &Device) -> (ObsBatch, Tensor<3>) {
        let rows: Vec<i64> = indices.iter().map(|&i| i as i64).collect();
        let rows = Tensor::<1, Int>::from_ints(rows.as_slice(), device);
        let pick5 = |t: &Tensor<5>| t.clone().select(0, rows.clone());
        let obs = ObsBatch {
            views: self
                .obs
                .views
                .iter()
                .map(|v| ViewFrames {
                    left: pick5(&v.left),
                    right: v.right.as_ref().map(pick5),
                    depth: None,
                })
                .collect(),
            state: self.obs.state.clone().select(0, rows.clone()),
        };
        (obs, self.actions.clone().select(0, rows))
    }
}

/// Each side's (forward, backward, optimizer) milliseconds per step, our peak RSS in MiB, and
/// the peer's closing report (its build, parameters and peak RSS).
struct Measured {
    params: usize,
    ours: Vec<[f64; 3]>,
    theirs: Vec<[f64; 3]>,
    peak_mib: Option<f64>,
    peer: Option<Value>,
}

/// The peer's step samples of one round reply.
fn peer_sample(reply: &Value) -> anyhow::Result<[f64; 3]> {
    let phases: Vec<f64> = reply["phases_ms"]
        .as_array()
        .into_iter()
        .flatten()
        .filter_map(Value::as_f64)
        .collect();
    match phases[..] {
        [f, b, o] => Ok([f, b, o]),
        _ => bail!("the PyTorch peer's round reply has no (forward, backward, optimizer): {reply}"),
    }
}

/// Median and p10-p90 of one phase over `samples`.
fn spread(samples: &[[f64; 3]], phase: Phase) -> Option<Spread> {
    Spread::of(&samples.iter().map(|s| phase.of(s)).collect::<Vec<_>>())
}

fn measure(
    variant: EncoderVariant,
    setup: &TrainStepSetup,
    device: &Device,
    peer: Option<&Peer>,
) -> anyhow::Result<Measured> {
    let (batch, size, views, workers) = (setup.batch, setup.size, setup.views, setup.workers);
    let device = device.clone().autodiff();
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let config = bench_policy(setup.preset, variant, views, size);
    let mut policy = untrained_policy(config, &device)?;
    // The peer's optimizer: torch's AdamW defaults with our epsilon and weight decay (the
    // moments' betas do not change the cost of a step).
    let mut optimizer = AdamWConfig::new()
        .with_epsilon(1e-8)
        .with_weight_decay(1e-6)
        .init();
    let obs = random_observation(batch, views, STATE_DIM, size, &device);
    let actions = Tensor::<3>::random(
        [batch, policy.config().horizon, ACTION_DIM],
        Distribution::Uniform(-1.0, 1.0),
        &device,
    );
    let params = policy.num_params();
    let peak = PeakRss::reset();
    // (forward, backward, optimizer) milliseconds of one step. burn Flex runs eagerly, so
    // `backward()` has computed every gradient when it returns; the forward and the optimizer
    // phases end on a value read back all the same.
    let source = FixedBatch { obs, actions };
    let all_rows: Vec<usize> = (0..batch).collect();
    let mut step = || -> anyhow::Result<[f64; 3]> {
        let start = std::time::Instant::now();
        let (forward, grads) = if workers > 1 {
            let (_, grads) = sharded_gradients(&policy, &source, &all_rows, workers, &mut rng)?;
            (std::time::Duration::ZERO, grads)
        } else {
            let loss = policy.loss(&source.obs, source.actions.clone(), &mut rng)?;
            let _ = loss.clone().into_scalar::<f32>();
            let forward = start.elapsed();
            (forward, GradientsParams::from_grads(loss.backward(), &policy))
        };
        let backward = start.elapsed();
        policy = optimizer.step(1e-4, policy.clone(), grads);
        let _ = policy.unet.final_conv.weight.val().into_data();
        let total = start.elapsed();
        let ms = |d: std::time::Duration| d.as_secs_f64() * 1e3;
        Ok([ms(forward), ms(backward - forward), ms(total - backward)])
    };
    step()?; // warm-up
    let mut peer = match peer {
        Some(peer) => {
            let mut args = peer::args([
                &"train",
                &"--interleaved",
                &"--variants",
                &serde_name(&variant),
                &"--views",
                &views,
            ]);
            args.extend(peer::training_shape(
                &serde_name(&setup.preset),
                batch,
                size,
                setup.repeats,
                setup.device.pytorch_device(),
            ));
            Some(RoundPeer::start(peer, peer::POLICY_SCRIPT, &args)?)
        }
        None => None,
    };
    let (mut ours, mut theirs) = (Vec::new(), Vec::new());
    peer::interleave(
        setup.repeats.max(1),
        peer.as_mut(),
        |_| {
            ours.push(step()?);
            Ok(())
        },
        |peer| {
            theirs.push(peer_sample(&peer.round()?)?);
            Ok(())
        },
    )?;
    Ok(Measured {
        params,
        ours,
        theirs,
        peak_mib: peak.and_then(|p| p.peak_mib()),
        peer: peer.map(RoundPeer::finish).transpose()?,
    })
}

/// What one `bench train-step` run measures, for every variant.
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct TrainStepSetup {
    pub preset: PolicyPreset,
    pub batch: usize,
    pub size: [usize; 2],
    pub views: usize,
    pub repeats: usize,
    pub workers: usize,
    pub device: DeviceChoice,
}

pub fn run(
    setup: TrainStepSetup,
    variants: &[EncoderVariant],
    peer: Option<&Peer>,
    json_out: Option<PathBuf>,
) -> anyhow::Result<()> {
    let context = crate::setup::RunContext::start();
    let TrainStepSetup {
        preset,
        batch,
        size,
        views,
        repeats,
        workers,
        device: choice,
    } = setup;
    if workers > 1 && choice != DeviceChoice::Cpu {
        bail!("--workers {workers} splits the batch over CPU cores; a GPU runs one worker (--workers 1)");
    }
    let device = choice.device()?;
    let names: Vec<String> = variants.iter().map(serde_name).collect();
    println!(
        "training step, batch {batch}, {views} view(s) of {}x{} stereo pairs x To 2, encoder preset {}, UNet cpu-small, on {} ({}), {workers} worker(s); {repeats} interleaved steps per side",
        size[0],
        size[1],
        serde_name(&preset),
        choice.name(),
        crate::setup::OUR_BUILD,
    );
    if peer.is_some() {
        println!(
            "cells: median [p10-p90]; ratio = ours / PyTorch (below 1: we are faster)\n\
             | encoder | phase | ours ms | PyTorch ms | ratio |\n|---|---|---|---|---|"
        );
    } else {
        println!("| encoder | phase | ms [p10-p90] |\n|---|---|---|");
    }
    let mut summary = Vec::new();
    let mut ours = serde_json::Map::new();
    let mut theirs = serde_json::Map::new();
    for (variant, name) in variants.iter().zip(&names) {
        let m = measure(*variant, &setup, &device, peer)?;
        let mut phases = serde_json::Map::new();
        // Data-parallel shards overlap forward and backward: one row holds both.
        let rows = if workers > 1 {
            vec![Phase::ForwardBackward]
        } else {
            vec![Phase::Forward, Phase::Backward]
        };
        for phase in rows.into_iter().chain([Phase::Optimizer, Phase::Step]) {
            let Some(mine) = spread(&m.ours, phase) else {
                continue;
            };
            phases.insert(phase.name().to_string(), mine.median.into());
            match spread(&m.theirs, phase) {
                Some(other) => println!(
                    "| {name} | {} | {} | {} | {:.2} |",
                    phase.name(),
                    mine.cell(0),
                    other.cell(0),
                    mine.median / other.median
                ),
                None => println!("| {name} | {} | {} |", phase.name(), mine.cell(0)),
            }
        }
        let step_ms = spread(&m.ours, Phase::Step).map_or(f64::NAN, |s| s.median);
        let peer_step_ms = spread(&m.theirs, Phase::Step).map(|s| s.median);
        ours.insert(
            name.clone(),
            serde_json::json!({
                "phases_ms": phases,
                "step_samples_ms": m.ours,
                "samples_per_s": batch as f64 / (step_ms / 1e3),
                "peak_rss_mib": m.peak_mib,
                "params": m.params,
            }),
        );
        if let Some(info) = &m.peer {
            theirs.insert(
                name.clone(),
                serde_json::json!({"step_samples_ms": m.theirs, "report": info}),
            );
        }
        let peer_value = |key: &str| m.peer.as_ref().map_or(Value::Null, |py| py[key].clone());
        summary.push((
            name.clone(),
            m.params,
            step_ms,
            m.peak_mib,
            peer_step_ms.map(|ms| batch as f64 / (ms / 1e3)),
            peer_value("peak_rss_mib"),
            peer_value("params"),
        ));
    }
    println!(
        "\n| encoder | parameters (ours / PyTorch) | samples/s (ours / PyTorch) | peak RSS MiB (ours / PyTorch) |\n|---|---|---|---|"
    );
    for (name, our_params, step_ms, peak_mib, sps, rss, params) in summary {
        let theirs_params = params["trainable"]
            .as_u64()
            .zip(params["frozen"].as_u64())
            .map(|(a, b)| a + b);
        let or_dash = |v: Option<String>| v.unwrap_or_else(|| "-".into());
        println!(
            "| {name} | {} / {} | {:.1} / {} | {} / {} |",
            our_params,
            or_dash(theirs_params.map(|p| p.to_string())),
            batch as f64 / (step_ms / 1e3),
            or_dash(sps.map(|s| format!("{s:.1}"))),
            or_dash(peak_mib.map(|p| format!("{p:.0}"))),
            or_dash(rss.as_f64().map(|p| format!("{p:.0}"))),
        );
    }
    if let Some(path) = json_out {
        let report = serde_json::json!({"setup": setup, "burn": ours, "pytorch": theirs});
        crate::setup::write_report(&path, &report, &context)?;
    }
    Ok(())
}
