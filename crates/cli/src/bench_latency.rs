//! `stereopolicy bench latency`: inference latency in the paper's setup (table 4): batch 1,
//! To 2, T 16, Da 7, one external and one wrist stereo view at 84x84, `paper` presets. Rows:
//! observation encoding, one denoising step (UNet forward with the FiLM condition cached), and
//! end to end with DDPM-100, DDIM-16 and DDIM-8; median and p90 after one warm-up. With
//! `--pytorch PYTHON`, bench/policy_pytorch.py measures the same rows on the same machine and
//! the table gains the PyTorch column and the ratio.

use std::path::PathBuf;

use anyhow::bail;

use crate::args::kebab_name;
use crate::bench::{random_observation, run_peer, timed, untrained_policy};
use crate::device::DeviceChoice;
use burn::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde_json::{Value, json};
use sp_diffusion::{SchedulerConfig, UnetPreset, standard_normal};
use sp_policy::encoder::{EncoderConfig, EncoderPreset, EncoderVariant};
use sp_policy::{PolicyConfig, count_params};

const STATE_DIM: usize = 10;
const ACTION_DIM: usize = 7;
const VIEWS: usize = 2;

/// One row of the table: (key as the PyTorch peer names it, label, median, p90).
type Row = (String, String, f64, f64);

fn measure(
    variant: EncoderVariant,
    preset: EncoderPreset,
    size: [usize; 2],
    repeats: usize,
    samplers: &[SchedulerConfig],
    device: &Device,
) -> anyhow::Result<(Vec<Row>, Value)> {
    let device = device.clone();
    let encoder = EncoderConfig::preset(variant, preset, VIEWS, size);
    let unet_preset = match preset {
        EncoderPreset::Paper => UnetPreset::Paper,
        EncoderPreset::CpuSmall => UnetPreset::CpuSmall,
    };
    let config = PolicyConfig::new(encoder, STATE_DIM, ACTION_DIM, unet_preset);
    let policy = untrained_policy(config, &device)?;
    let obs = random_observation(1, VIEWS, STATE_DIM, size, &device);
    let name = kebab_name(&variant);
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
    let x = standard_normal([1, 16, ACTION_DIM], &device, &mut rng);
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

pub fn bench_latency(
    variants: &[EncoderVariant],
    preset: EncoderPreset,
    size: [usize; 2],
    repeats: usize,
    samplers: &[SchedulerConfig],
    pytorch: Option<PathBuf>,
    json_out: Option<PathBuf>,
    choice: DeviceChoice,
) -> anyhow::Result<()> {
    let device = choice.device()?;
    println!(
        "inference latency: batch 1, To 2, T 16, Da {ACTION_DIM}, {VIEWS} stereo views of {}x{}, preset {preset:?}; burn on {} ({} CPU threads available)",
        size[0],
        size[1],
        choice.name(),
        std::thread::available_parallelism().map_or(1, |n| n.get())
    );
    // The peer runs first, so our rows print as they are measured, beside its numbers.
    let reference = match &pytorch {
        Some(python) => Some(run_pytorch(
            python, variants, preset, size, repeats, samplers, choice,
        )?),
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
        let (measured, counts) = measure(variant, preset, size, repeats, samplers, &device)?;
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
        params.insert(kebab_name(&variant), counts);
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
        crate::bench::write_report(&path, &report)?;
    }
    Ok(())
}

fn run_pytorch(
    python: &PathBuf,
    variants: &[EncoderVariant],
    preset: EncoderPreset,
    size: [usize; 2],
    repeats: usize,
    samplers: &[SchedulerConfig],
    device: DeviceChoice,
) -> anyhow::Result<Value> {
    let names: Vec<String> = variants.iter().map(kebab_name).collect();
    if preset != EncoderPreset::Paper || size != [84, 84] {
        bail!("the PyTorch peer measures the paper setup only (--preset paper, 84x84 images)");
    }
    let repeats = repeats.to_string();
    let rows: Vec<String> = ["encode".to_string(), "step".to_string()]
        .into_iter()
        .chain(samplers.iter().map(SchedulerConfig::label))
        .collect();
    run_peer(
        python,
        "policy_pytorch.py",
        &[
            "latency",
            "--variants",
            &names.join(","),
            "--repeats",
            &repeats,
            "--rows",
            &rows.join(","),
            "--device",
            device.pytorch_device(),
        ],
    )
}
