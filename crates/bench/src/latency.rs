//! `stereopolicy bench latency`: inference latency in the paper's setup (table 4): batch 1,
//! To 2, T 16, Da 7, one external and one wrist stereo view at 84x84, `paper` presets. Rows:
//! observation encoding, one denoising step (UNet forward with the FiLM condition cached), and
//! end to end with DDPM-100, DDIM-16 and DDIM-8; median and p90 after one warm-up. With
//! `--pytorch PYTHON`, bench/policy_pytorch.py measures the same rows on the same machine and
//! the table gains the PyTorch column and the ratio.

use std::path::PathBuf;

use anyhow::bail;
use burn::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde_json::{Value, json};
use sp_diffusion::{SchedulerConfig, standard_normal};
use sp_policy::encoder::EncoderVariant;
use sp_policy::{PolicyPreset, count_params};

use crate::device::DeviceChoice;
use crate::setup::{
    LATENCY_ACTION_DIM, STATE_DIM, policy_config, random_observation, serde_name as name, timed,
    untrained_policy,
};
use crate::{Peer, peer};

/// The paper's setup: an external and a wrist stereo view.
const VIEWS: usize = 2;

/// What one `bench latency` run measures.
#[derive(Debug, Clone)]
pub struct LatencySetup {
    pub variants: Vec<EncoderVariant>,
    pub preset: PolicyPreset,
    pub size: [usize; 2],
    pub repeats: usize,
    /// End-to-end samplers to time.
    pub samplers: Vec<SchedulerConfig>,
    pub device: DeviceChoice,
}

/// One row of the table: (key as the PyTorch peer names it, label, median, p90).
type Row = (String, String, f64, f64);

fn measure(
    variant: EncoderVariant,
    setup: &LatencySetup,
    device: &Device,
) -> anyhow::Result<(Vec<Row>, Value)> {
    let LatencySetup {
        preset,
        size,
        repeats,
        ref samplers,
        ..
    } = *setup;
    let device = device.clone();
    let config = policy_config(preset, variant, VIEWS, size, LATENCY_ACTION_DIM);
    let horizon = config.horizon;
    let policy = untrained_policy(config, &device)?;
    let obs = random_observation(1, VIEWS, STATE_DIM, size, &device);
    let name = name(&variant);
    let mut rows = Vec::new();
    let mut row = |key: &str, label: &str, (median, p90): (f64, f64)| {
        rows.push((format!("{name}/{key}"), format!("{name}: {label}"), median, p90));
    };
    let cond = policy.global_condition(&obs)?;
    row(
        "encode",
        "observation encoding",
        timed(repeats, || {
            let _ = policy.global_condition(&obs).map(|c| c.into_data());
        }),
    );
    let cache = policy.unet.prepare_condition(cond);
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let x = standard_normal([1, horizon, LATENCY_ACTION_DIM], &device, &mut rng);
    let t = Tensor::<1>::from_floats([50.0], &device);
    row(
        "step",
        "one denoising step",
        timed(repeats, || {
            let _ = policy
                .unet
                .forward_cached(x.clone(), t.clone(), &cache)
                .into_data();
        }),
    );
    for scheduler in samplers {
        let key = scheduler.label();
        // Long samplers get fewer repeats.
        let n = if scheduler.inference_steps > 20 {
            (repeats / 5).max(3)
        } else {
            repeats
        };
        let key = key.as_str();
        let sampler = policy.clone().with_scheduler(scheduler.clone())?;
        row(
            key,
            &format!("end to end, {key}"),
            timed(n, || {
                let _ = sampler.sample(&obs, &mut rng).map(|a| a.into_data());
            }),
        );
    }
    let counts = count_params(&policy);
    Ok((rows, serde_json::to_value(counts)?))
}

pub fn run(setup: &LatencySetup, peer: Option<&Peer>, json_out: Option<PathBuf>) -> anyhow::Result<()> {
    let context = crate::setup::RunContext::start();
    let LatencySetup {
        ref variants,
        preset,
        size,
        device: choice,
        ..
    } = *setup;
    let device = choice.device()?;
    println!(
        "inference latency: batch 1, To 2, T 16, Da {LATENCY_ACTION_DIM}, {VIEWS} stereo views of {}x{}, preset {}; burn on {} ({} CPU threads available)",
        size[0],
        size[1],
        name(&preset),
        choice.name(),
        std::thread::available_parallelism().map_or(1, |n| n.get())
    );
    // The peer runs first, so our rows print as they are measured, beside its numbers.
    let reference = match peer {
        Some(peer) => Some(run_peer(peer, setup)?),
        None => None,
    };
    match &reference {
        Some(py) => println!(
            "(PyTorch {} on {}, {} threads)\n| measurement | burn median ms | burn p90 ms | PyTorch median ms | burn / PyTorch |\n|---|---|---|---|---|",
            py["torch"], py["device"], py["threads"]
        ),
        None => println!("| measurement | median ms | p90 ms |\n|---|---|---|"),
    }
    let mut rows = Vec::new();
    let mut params = serde_json::Map::new();
    for &variant in variants {
        let (measured, counts) = measure(variant, setup, &device)?;
        for (key, label, median, p90) in &measured {
            match &reference {
                Some(py) => {
                    let theirs = py["ms"][key].as_f64().unwrap_or(f64::NAN);
                    println!(
                        "| {label} | {median:.1} | {p90:.1} | {theirs:.1} | {:.2} |",
                        median / theirs
                    );
                }
                None => println!("| {label} | {median:.1} | {p90:.1} |"),
            }
        }
        rows.extend(measured);
        params.insert(name(&variant), counts);
    }
    if let Some(py) = &reference {
        println!(
            "parameters: ours {} / PyTorch {}",
            Value::Object(params.clone()),
            py["params"]
        );
    }
    if let Some(path) = json_out {
        let ours: serde_json::Map<String, Value> = rows
            .iter()
            .map(|(k, _, m, p)| (k.clone(), json!({"median_ms": m, "p90_ms": p})))
            .collect();
        let report = json!({"device": choice, "burn": ours, "params": params, "pytorch": reference});
        crate::setup::write_report(&path, &report, &context)?;
    }
    Ok(())
}

fn run_peer(peer: &Peer, setup: &LatencySetup) -> anyhow::Result<Value> {
    if setup.preset != PolicyPreset::Paper || setup.size != [84, 84] {
        bail!("the PyTorch peer measures the paper setup only (--preset paper, 84x84 images)");
    }
    let variants: Vec<String> = setup.variants.iter().map(name).collect();
    let rows: Vec<String> = ["encode".to_string(), "step".to_string()]
        .into_iter()
        .chain(setup.samplers.iter().map(SchedulerConfig::label))
        .collect();
    let args = peer::args([
        &"latency",
        &"--variants",
        &variants.join(","),
        &"--repeats",
        &setup.repeats,
        &"--rows",
        &rows.join(","),
        &"--device",
        &setup.device.pytorch_device(),
    ]);
    peer.run(peer::POLICY_SCRIPT, &args)
}
