//! `stereopolicy bench`: latency of the diffusion head, optionally side by side with the
//! PyTorch reference (bench/unet_pytorch.py) in the same run. Medians over repeats.

use std::path::PathBuf;
use std::process::Command;
use std::time::Instant;

use anyhow::{Context, bail};
use burn::prelude::*;
use clap::{Args, Subcommand};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde_json::Value;
use sp_diffusion::{SchedulerConfig, UnetConfig, UnetPreset, sample_chunk, standard_normal};

#[derive(Args)]
pub struct BenchArgs {
    #[command(subcommand)]
    what: BenchWhat,
}

#[derive(Subcommand)]
enum BenchWhat {
    /// Batch-1 UNet forward, cached denoising step, and full DDPM/DDIM sampling.
    Unet {
        #[arg(long, default_value = "cpu-small")]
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
}

/// Median wall time in milliseconds of `repeats` calls after one warm-up.
fn median_ms(repeats: usize, mut f: impl FnMut()) -> f64 {
    f();
    let mut times: Vec<f64> = (0..repeats.max(1))
        .map(|_| {
            let start = Instant::now();
            f();
            start.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    times.sort_by(f64::total_cmp);
    times[times.len() / 2]
}

pub fn run(args: BenchArgs) -> anyhow::Result<()> {
    let BenchWhat::Unet {
        preset,
        action_dim,
        cond_dim,
        repeats,
        pytorch,
    } = args.what;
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
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../bench/unet_pytorch.py");
    let preset = serde_json::to_value(preset)?;
    let output = Command::new(python)
        .arg(&script)
        .args(["--preset", preset.as_str().unwrap_or("cpu-small")])
        .args([
            "--action-dim",
            &action_dim.to_string(),
            "--cond-dim",
            &cond_dim.to_string(),
        ])
        .args(["--repeats", &repeats.to_string()])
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
