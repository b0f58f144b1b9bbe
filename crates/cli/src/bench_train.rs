//! `stereopolicy bench train-step`: one optimisation step of the whole policy (loss, backward,
//! AdamW) per encoder variant, split into its three phases, with samples/s and the peak resident
//! memory of the step. With `--pytorch PYTHON`, bench/policy_pytorch.py measures the same rows on
//! the same machine and the table gains the PyTorch column and the ratio.
//!
//! With `--workers N` (N > 1) the step runs data-parallel as `train --workers N` does
//! (`sp_train::data_parallel`): forward and backward then overlap across the shards and are timed
//! as one phase.
//!
//! Setup: UNet cpu-small, Ds 10, Da 10, To 2, T 16, AdamW lr 1e-4, random images in [-1, 1].

use std::path::PathBuf;

use anyhow::bail;

use burn::optim::{AdamWConfig, GradientsParams};
use burn::prelude::*;
use burn::tensor::Distribution;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde_json::Value;
use sp_diffusion::UnetPreset;
use sp_policy::encoder::{EncoderConfig, EncoderPreset, EncoderVariant};
use sp_policy::{ObsBatch, PolicyConfig, ViewFrames};
use sp_train::BatchSource;
use sp_train::data_parallel::sharded_gradients;

use crate::args::kebab_name;
use crate::bench::{random_observation, run_peer, untrained_policy};
use crate::device::DeviceChoice;
use crate::memory::PeakRss;

/// Ds and Da of the benchmarked policies (the PyTorch peer uses the same).
pub const STATE_DIM: usize = 10;
pub const ACTION_DIM: usize = 10;
const PHASES: [&str; 4] = ["forward", "backward", "optimizer", "step"];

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
                })
                .collect(),
            state: self.obs.state.clone().select(0, rows.clone()),
        };
        (obs, self.actions.clone().select(0, rows))
    }
}

/// Median milliseconds of each phase and of the whole step, and the peak RSS in MiB.
struct Measured {
    params: usize,
    ms: [f64; 4],
    peak_mib: Option<f64>,
}

fn measure(
    variant: EncoderVariant,
    preset: EncoderPreset,
    batch: usize,
    size: [usize; 2],
    views: usize,
    repeats: usize,
    workers: usize,
    device: &Device,
) -> anyhow::Result<Measured> {
    let device = device.clone().autodiff();
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let encoder = EncoderConfig::preset(variant, preset, views, size);
    let config = PolicyConfig::new(encoder, STATE_DIM, ACTION_DIM, UnetPreset::CpuSmall);
    let mut policy = untrained_policy(config, &device)?;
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
            let (_, grads) = sharded_gradients(&policy, &source, &all_rows, workers, 1, &mut rng)?;
            (std::time::Duration::ZERO, grads)
        } else {
            let loss = policy.loss(&source.obs, source.actions.clone(), 1, &mut rng)?;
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
    step()?; // warm-up, and the only place an error can surface
    let samples: Vec<[f64; 3]> = (0..repeats.max(1)).map(|_| step()).collect::<Result<_, _>>()?;
    let median = |f: &dyn Fn(&[f64; 3]) -> f64| {
        let mut v: Vec<f64> = samples.iter().map(f).collect();
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    Ok(Measured {
        params,
        ms: [
            median(&|s| s[0]),
            median(&|s| s[1]),
            median(&|s| s[2]),
            median(&|s| s.iter().sum()),
        ],
        peak_mib: peak.and_then(|p| p.peak_mib()),
    })
}

/// What one `bench train-step` run measures, for every variant.
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct TrainStepSetup {
    pub preset: EncoderPreset,
    pub batch: usize,
    pub size: [usize; 2],
    pub views: usize,
    pub repeats: usize,
    pub workers: usize,
    pub device: DeviceChoice,
}

pub fn bench_train_step(
    setup: TrainStepSetup,
    variants: &[EncoderVariant],
    pytorch: Option<PathBuf>,
    json_out: Option<PathBuf>,
) -> anyhow::Result<()> {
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
    let names: Vec<String> = variants.iter().map(kebab_name).collect();
    // The peer runs first so that our rows print as they are measured.
    let reference = match &pytorch {
        Some(python) => {
            let preset = kebab_name(&preset);
            let (batch, repeats) = (batch.to_string(), repeats.to_string());
            let (h, w) = (size[0].to_string(), size[1].to_string());
            let views = views.to_string();
            let args = [
                "train",
                "--variants",
                &names.join(","),
                "--preset",
                &preset,
                "--batch-size",
                &batch,
                "--image-size",
                &h,
                &w,
                "--views",
                &views,
                "--repeats",
                &repeats,
                "--device",
                choice.pytorch_device(),
            ];
            Some(run_peer(python, "policy_pytorch.py", &args)?)
        }
        None => None,
    };
    println!(
        "training step, batch {batch}, {views} view(s) of {}x{} stereo pairs x To 2, encoder preset {preset:?}, UNet cpu-small, on {}, {workers} worker(s); median of {repeats}",
        size[0],
        size[1],
        choice.name()
    );
    match &reference {
        Some(py) => println!(
            "PyTorch {} with {} threads in the same run; ratio = ours / PyTorch (below 1: we are faster)\n\
             | encoder | phase | ours ms | PyTorch ms | ratio |\n|---|---|---|---|---|",
            py["torch"], py["threads"]
        ),
        None => println!("| encoder | phase | ms |\n|---|---|---|"),
    }
    let mut summary = Vec::new();
    let mut ours = serde_json::Map::new();
    for (variant, name) in variants.iter().zip(&names) {
        let m = measure(*variant, preset, batch, size, views, repeats, workers, &device)?;
        let mut phases = serde_json::Map::new();
        for (phase, ms) in PHASES.iter().zip(m.ms) {
            // Data-parallel shards overlap forward and backward: one "backward" row holds both.
            let phase = match (workers > 1, *phase) {
                (true, "forward") => continue,
                (true, "backward") => "forward + backward",
                (_, phase) => phase,
            };
            phases.insert(phase.to_string(), ms.into());
            match reference.as_ref().and_then(|py| match phase {
                "forward + backward" => Some(
                    py["phases_ms"][name]["forward"].as_f64()?
                        + py["phases_ms"][name]["backward"].as_f64()?,
                ),
                _ => py["phases_ms"][name][phase].as_f64(),
            }) {
                Some(theirs) => println!(
                    "| {name} | {phase} | {ms:.0} | {theirs:.0} | {:.2} |",
                    ms / theirs
                ),
                None => println!("| {name} | {phase} | {ms:.0} |"),
            }
        }
        ours.insert(
            name.clone(),
            serde_json::json!({
                "phases_ms": phases,
                "samples_per_s": batch as f64 / (m.ms[3] / 1e3),
                "peak_rss_mib": m.peak_mib,
                "params": m.params,
            }),
        );
        let peer = |key: &str| reference.as_ref().map_or(Value::Null, |py| py[key][name].clone());
        summary.push((
            name.clone(),
            m,
            peer("samples_per_s"),
            peer("peak_rss_mib"),
            peer("params"),
        ));
    }
    println!(
        "\n| encoder | parameters (ours / PyTorch) | samples/s (ours / PyTorch) | peak RSS MiB (ours / PyTorch) |\n|---|---|---|---|"
    );
    for (name, m, sps, rss, params) in summary {
        let theirs_params = params["trainable"]
            .as_u64()
            .zip(params["frozen"].as_u64())
            .map(|(a, b)| a + b);
        let or_dash = |v: Option<String>| v.unwrap_or_else(|| "-".into());
        println!(
            "| {name} | {} / {} | {:.1} / {} | {} / {} |",
            m.params,
            or_dash(theirs_params.map(|p| p.to_string())),
            batch as f64 / (m.ms[3] / 1e3),
            or_dash(sps.as_f64().map(|s| format!("{s:.1}"))),
            or_dash(m.peak_mib.map(|p| format!("{p:.0}"))),
            or_dash(rss.as_f64().map(|p| format!("{p:.0}"))),
        );
    }
    if let Some(path) = json_out {
        let report = serde_json::json!({"setup": setup, "burn": ours, "pytorch": reference});
        crate::bench::write_report(&path, &report)?;
    }
    Ok(())
}
