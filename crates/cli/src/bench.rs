//! `stereopolicy bench`: latency of the diffusion head, optionally side by side with the
//! PyTorch reference (bench/unet_pytorch.py) in the same run. Medians over repeats.

use std::path::PathBuf;
use std::process::Command;
use std::time::Instant;

use crate::args::kebab;
use anyhow::{Context, bail};
use burn::prelude::*;
use burn::tensor::Distribution;
use clap::{Args, Subcommand};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde_json::Value;
use sp_diffusion::{SchedulerConfig, UnetConfig, UnetPreset, sample_chunk, standard_normal};
use sp_policy::encoder::{EncoderPreset, EncoderVariant};
use sp_policy::{DiffusionPolicy, LinearNormalizer, ObsBatch, PolicyConfig, ViewFrames};

use crate::device::DeviceChoice;

#[derive(Args)]
pub struct BenchArgs {
    #[command(subcommand)]
    what: BenchWhat,
}

#[derive(Subcommand)]
enum BenchWhat {
    /// Batch-1 UNet forward, cached denoising step, and full DDPM/DDIM sampling.
    Unet {
        #[arg(long, default_value = "cpu-small", value_parser = kebab::<UnetPreset>)]
        preset: UnetPreset,
        #[arg(long, default_value_t = 10)]
        action_dim: usize,
        #[arg(long, default_value_t = 274)]
        cond_dim: usize,
        /// Timed repeats per measurement (after one warm-up).
        #[arg(long, default_value_t = 20)]
        repeats: usize,
        /// Python interpreter with torch installed: also time the PyTorch reference.
        #[arg(long)]
        pytorch: Option<PathBuf>,
    },
    /// One training step (loss, backward, AdamW) of the whole policy, per encoder variant.
    TrainStep {
        #[arg(long, default_value = "cpu-small", value_parser = kebab::<EncoderPreset>)]
        preset: EncoderPreset,
        #[arg(long, default_value_t = 64)]
        batch_size: usize,
        #[arg(long, num_args = 2, value_names = ["H", "W"], default_values_t = [64, 64])]
        image_size: Vec<usize>,
        #[arg(long, default_value_t = 1)]
        views: usize,
        #[arg(long, default_value_t = 5)]
        repeats: usize,
        /// Encoder variants to time (comma-separated).
        #[arg(long, value_delimiter = ',', default_value = "stereo,rgb,multi-view", value_parser = kebab::<EncoderVariant>)]
        variants: Vec<EncoderVariant>,
        /// Data-parallel workers sharing the batch, as `train --workers` (1: one thread).
        #[arg(long, default_value_t = 1)]
        workers: usize,
        /// Also write the rows (and the PyTorch peer's) as JSON here.
        #[arg(long)]
        json: Option<PathBuf>,
        /// Compute device: cpu (burn Flex), or wgpu / cuda in builds with that feature.
        #[arg(long, value_enum, default_value = "cpu")]
        device: DeviceChoice,
        /// Python interpreter with torch: also run bench/policy_pytorch.py and print the ratio.
        #[arg(long)]
        pytorch: Option<PathBuf>,
    },
    /// Where a StereoPolicy-DP training step spends its time: the backbone, FPN, Stereo
    /// Transformer and UNet + loss each alone, forward and backward.
    TrainParts {
        #[arg(long, default_value = "cpu-small", value_parser = kebab::<EncoderPreset>)]
        preset: EncoderPreset,
        #[arg(long, default_value_t = 32)]
        batch_size: usize,
        #[arg(long, num_args = 2, value_names = ["H", "W"], default_values_t = [64, 64])]
        image_size: Vec<usize>,
        #[arg(long, default_value_t = 5)]
        repeats: usize,
        /// Compute threads on both sides.
        #[arg(long, default_value_t = 1)]
        threads: usize,
        /// Also write the rows (and the PyTorch peer's) as JSON here.
        #[arg(long)]
        json: Option<PathBuf>,
        /// Compute device: cpu (burn Flex), or wgpu / cuda in builds with that feature.
        #[arg(long, value_enum, default_value = "cpu")]
        device: DeviceChoice,
        /// Python interpreter with torch: also run bench/policy_pytorch.py and print the ratio.
        #[arg(long)]
        pytorch: Option<PathBuf>,
    },
    /// Inference latency in the paper's setup (2 stereo views of 84x84, batch 1, Da 7):
    /// encoding, one denoising step, end to end with DDPM-100 / DDIM-16 / DDIM-8.
    Latency {
        #[arg(long, value_delimiter = ',', default_value = "rgb,stereo", value_parser = kebab::<EncoderVariant>)]
        variants: Vec<EncoderVariant>,
        #[arg(long, default_value = "paper", value_parser = kebab::<EncoderPreset>)]
        preset: EncoderPreset,
        #[arg(long, num_args = 2, value_names = ["H", "W"], default_values_t = [84, 84])]
        image_size: Vec<usize>,
        #[arg(long, default_value_t = 10)]
        repeats: usize,
        /// End-to-end samplers to time.
        #[arg(long, value_delimiter = ',', default_value = "ddpm-100,ddim-16,ddim-8", value_parser = crate::args::scheduler)]
        samplers: Vec<SchedulerConfig>,
        /// Compute device: cpu (burn Flex), or wgpu / cuda in builds with that feature.
        #[arg(long, value_enum, default_value = "cpu")]
        device: DeviceChoice,
        /// Python interpreter with torch: also run bench/policy_pytorch.py and print the ratio.
        #[arg(long)]
        pytorch: Option<PathBuf>,
        /// Also write the rows as JSON here.
        #[arg(long)]
        json: Option<PathBuf>,
    },
    /// Benchmark simulation speed per task: env steps/s and rendered stereo pairs/s, one worker.
    Sim {
        #[arg(long, value_delimiter = ',', default_value = "reach,pick-place,insert,hang", value_parser = kebab::<sp_sim::TaskKind>)]
        tasks: Vec<sp_sim::TaskKind>,
        #[arg(long, num_args = 2, value_names = ["H", "W"], default_values_t = [64, 64])]
        image_size: Vec<usize>,
        /// Add the wrist stereo camera as a second view.
        #[arg(long)]
        wrist: bool,
        /// Seconds per measurement.
        #[arg(long, default_value_t = 5.0)]
        seconds: f64,
    },
    /// Round-trip latency of `serve` on loopback with 1 and more concurrent clients.
    Serve {
        /// A checkpoint to serve; without one, an untrained cpu-small StereoPolicy-DP at 64x64.
        #[arg(long)]
        checkpoint: Option<PathBuf>,
        #[arg(long, value_delimiter = ',', default_value = "ddim-8,ddpm-100", value_parser = crate::args::scheduler)]
        schedulers: Vec<SchedulerConfig>,
        #[arg(long, value_delimiter = ',', default_value = "1,8")]
        clients: Vec<usize>,
        /// Timed requests per client.
        #[arg(long, default_value_t = 30)]
        requests: usize,
    },
}

/// (median, p90) wall time in milliseconds of `repeats` calls after one warm-up.
pub fn timed(repeats: usize, mut f: impl FnMut()) -> (f64, f64) {
    f();
    let mut times: Vec<f64> = (0..repeats.max(1))
        .map(|_| {
            let start = Instant::now();
            f();
            start.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    times.sort_by(f64::total_cmp);
    let at = |q: f64| times[((times.len() - 1) as f64 * q).round() as usize];
    (at(0.5), at(0.9))
}

/// Median wall time in milliseconds of `repeats` calls after one warm-up.
fn median_ms(repeats: usize, f: impl FnMut()) -> f64 {
    timed(repeats, f).0
}

pub fn run(args: BenchArgs) -> anyhow::Result<()> {
    match args.what {
        BenchWhat::Latency {
            variants,
            preset,
            image_size,
            repeats,
            samplers,
            device,
            pytorch,
            json,
        } => crate::bench_latency::bench_latency(
            &variants,
            preset,
            [image_size[0], image_size[1]],
            repeats,
            &samplers,
            pytorch,
            json,
            device,
        ),
        BenchWhat::Sim {
            tasks,
            image_size,
            wrist,
            seconds,
        } => crate::bench_sim::bench_sim(&tasks, [image_size[0], image_size[1]], wrist, seconds),
        BenchWhat::Serve {
            checkpoint,
            schedulers,
            clients,
            requests,
        } => crate::bench_serve::bench_serve(checkpoint, &schedulers, &clients, requests),
        BenchWhat::Unet {
            preset,
            action_dim,
            cond_dim,
            repeats,
            pytorch,
        } => bench_unet(preset, action_dim, cond_dim, repeats, pytorch),
        BenchWhat::TrainParts {
            preset,
            batch_size,
            image_size,
            repeats,
            threads,
            device,
            json,
            pytorch,
        } => crate::bench_parts::bench_train_parts(
            crate::bench_parts::PartsSetup {
                preset,
                batch: batch_size,
                size: [image_size[0], image_size[1]],
                repeats,
                threads,
                device,
            },
            pytorch,
            json,
        ),
        BenchWhat::TrainStep {
            preset,
            batch_size,
            image_size,
            views,
            repeats,
            variants,
            workers,
            device,
            json,
            pytorch,
        } => crate::bench_train::bench_train_step(
            crate::bench_train::TrainStepSetup {
                preset,
                batch: batch_size,
                size: [image_size[0], image_size[1]],
                views,
                repeats,
                workers,
                device,
            },
            &variants,
            pytorch,
            json,
        ),
    }
}

/// A freshly initialised policy for `config` with identity normalizers (benches feed it data
/// already in [-1, 1]).
pub fn untrained_policy(config: PolicyConfig, device: &Device) -> anyhow::Result<DiffusionPolicy> {
    let (ds, da) = (config.state_dim, config.action_dim);
    Ok(DiffusionPolicy::new(
        config,
        LinearNormalizer::identity(ds),
        LinearNormalizer::identity(da),
        device,
    )?)
}

/// Random observations: `views` stereo pairs (B, To 2, 3, H, W) in [-1, 1] and states
/// (B, To 2, Ds), the input every bench feeds the policy.
pub fn random_observation(
    batch: usize,
    views: usize,
    state_dim: usize,
    size: [usize; 2],
    device: &Device,
) -> ObsBatch {
    let image = || {
        Tensor::<5>::random(
            [batch, 2, 3, size[0], size[1]],
            Distribution::Uniform(-1.0, 1.0),
            device,
        )
    };
    ObsBatch {
        views: (0..views)
            .map(|_| ViewFrames {
                left: image(),
                right: Some(image()),
            })
            .collect(),
        state: Tensor::random([batch, 2, state_dim], Distribution::Uniform(-1.0, 1.0), device),
    }
}

fn bench_unet(
    preset: UnetPreset,
    action_dim: usize,
    cond_dim: usize,
    repeats: usize,
    pytorch: Option<PathBuf>,
) -> anyhow::Result<()> {
    let device = Device::flex();
    let config = UnetConfig::preset(preset, action_dim, cond_dim);
    let unet = config.init(&device)?;
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let sample = standard_normal([1, config.horizon, action_dim], &device, &mut rng);
    let cond = standard_normal([1, cond_dim], &device, &mut rng);
    let t = Tensor::<1>::from_floats([50.0], &device);
    let sync = |x: Tensor<3>| x.into_data();
    let sample_repeats = (repeats / 5).max(3);

    let forward = median_ms(repeats, || {
        sync(unet.forward(sample.clone(), t.clone(), cond.clone()));
    });
    let cache = unet.prepare_condition(cond.clone());
    let cached = median_ms(repeats, || {
        sync(unet.forward_cached(sample.clone(), t.clone(), &cache));
    });
    let mut sampling = Vec::new();
    for (name, scheduler) in [
        ("ddpm-100", SchedulerConfig::ddpm()),
        ("ddim-8", SchedulerConfig::ddim(8)),
    ] {
        let scheduler = scheduler.build()?;
        let n = if name == "ddpm-100" {
            sample_repeats
        } else {
            repeats
        };
        let ms = median_ms(n, || {
            sync(sample_chunk(&unet, scheduler.as_ref(), cond.clone(), &mut rng));
        });
        sampling.push((name, ms));
    }
    let mut rows: Vec<(String, f64)> = vec![
        ("forward (uncached), batch 1".into(), forward),
        ("denoising step (FiLM cached), batch 1".into(), cached),
    ];
    rows.extend(
        sampling
            .iter()
            .map(|(n, ms)| (format!("sample chunk {n}, batch 1"), *ms)),
    );

    let reference = match pytorch {
        Some(python) => Some(run_pytorch(&python, preset, action_dim, cond_dim, repeats)?),
        None => None,
    };
    println!(
        "UNet {:?} Da={action_dim} G={cond_dim} T={}: {} parameters, burn Flex on CPU, {} threads available",
        config.down_dims,
        config.horizon,
        unet.num_params(),
        std::thread::available_parallelism().map_or(1, |n| n.get())
    );
    match &reference {
        Some(py) => {
            println!("| measurement | burn ms (median) | PyTorch ms (median) | burn / PyTorch |");
            println!("|---|---|---|---|");
            let keys = ["forward", "forward", "ddpm-100", "ddim-8"];
            for ((name, ms), key) in rows.iter().zip(keys) {
                let py_ms = py.get(key).and_then(Value::as_f64).unwrap_or(f64::NAN);
                println!("| {name} | {ms:.2} | {py_ms:.2} | {:.2} |", ms / py_ms);
            }
            println!(
                "(PyTorch: {}; the reference has no FiLM cache, so its step time is its forward)",
                py["torch"]
            );
        }
        None => {
            println!("| measurement | burn ms (median) |");
            println!("|---|---|");
            for (name, ms) in &rows {
                println!("| {name} | {ms:.2} |");
            }
        }
    }
    Ok(())
}

fn run_pytorch(
    python: &PathBuf,
    preset: UnetPreset,
    action_dim: usize,
    cond_dim: usize,
    repeats: usize,
) -> anyhow::Result<Value> {
    let preset = crate::args::kebab_name(&preset);
    let (action_dim, cond_dim, repeats) = (action_dim.to_string(), cond_dim.to_string(), repeats.to_string());
    run_peer(
        python,
        "unet_pytorch.py",
        &[
            "--preset",
            &preset,
            "--action-dim",
            &action_dim,
            "--cond-dim",
            &cond_dim,
            "--repeats",
            &repeats,
        ],
    )
}

/// Runs `bench/<script>` with `python` and parses the JSON object on its last output line.
/// Writes a bench report as pretty JSON to `path`.
pub fn write_report(path: &std::path::Path, report: &Value) -> anyhow::Result<()> {
    std::fs::write(path, serde_json::to_string_pretty(report)?)
        .with_context(|| format!("writing {}", path.display()))
}

pub fn run_peer(python: &PathBuf, script: &str, args: &[&str]) -> anyhow::Result<Value> {
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../bench")
        .join(script);
    let output = Command::new(python)
        .arg(&script)
        .args(args)
        .output()
        .with_context(|| format!("running {} {}", python.display(), script.display()))?;
    if !output.status.success() {
        bail!(
            "{} failed: {}",
            script.display(),
            String::from_utf8_lossy(&output.stderr)
        );
    }
    let stdout = String::from_utf8_lossy(&output.stdout);
    let last = stdout.lines().last().unwrap_or_default();
    serde_json::from_str(last).with_context(|| format!("parsing the PyTorch bench output `{last}`"))
}
