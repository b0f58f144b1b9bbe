//! `stereopolicy bench unet`: the diffusion head alone at batch 1 (the UNet forward, the
//! denoising step with the FiLM condition cached, whole DDPM-100 and DDIM-8 sampling loops),
//! optionally beside the reference ConditionalUnet1D in PyTorch (`bench/unet_pytorch.py`).

use burn::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde_json::Value;
use sp_diffusion::{SchedulerConfig, sample_chunk, standard_normal};
use sp_policy::PolicyPreset;

use crate::Peer;
use crate::setup::timed;

/// What one `bench unet` run measures.
#[derive(Debug, Clone, Copy)]
pub struct UnetSetup {
    /// The policy preset whose UNet is timed.
    pub preset: PolicyPreset,
    pub action_dim: usize,
    pub cond_dim: usize,
    pub repeats: usize,
}

/// One row: the peer's key for the same measurement, our label and median milliseconds.
struct Row {
    peer_key: &'static str,
    label: String,
    ms: f64,
}

pub fn run(setup: UnetSetup, peer: Option<&Peer>) -> anyhow::Result<()> {
    let UnetSetup {
        preset,
        action_dim,
        cond_dim,
        repeats,
    } = setup;
    let device = Device::flex();
    let config = preset.unet().config(action_dim, cond_dim, 16);
    let unet = config.init(&device)?;
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let sample = standard_normal([1, config.horizon, action_dim], &device, &mut rng);
    let cond = standard_normal([1, cond_dim], &device, &mut rng);
    let t = Tensor::<1>::from_floats([50.0], &device);
    let sync = |x: Tensor<3>| x.into_data();
    let median = |n: usize, f: &mut dyn FnMut()| timed(n, f).0;

    let mut rows = vec![Row {
        peer_key: "forward",
        label: "forward (uncached), batch 1".into(),
        ms: median(repeats, &mut || {
            sync(unet.forward(sample.clone(), t.clone(), cond.clone()));
        }),
    }];
    let cache = unet.prepare_condition(cond.clone());
    rows.push(Row {
        // The reference has no FiLM cache: its step is its forward.
        peer_key: "forward",
        label: "denoising step (FiLM cached), batch 1".into(),
        ms: median(repeats, &mut || {
            sync(unet.forward_cached(sample.clone(), t.clone(), &cache));
        }),
    });
    for (peer_key, sampler) in [
        ("ddpm-100", SchedulerConfig::ddpm()),
        ("ddim-8", SchedulerConfig::ddim(8)),
    ] {
        let scheduler = sampler.build()?;
        // Long loops get fewer repeats.
        let n = if sampler.inference_steps > 20 {
            (repeats / 5).max(3)
        } else {
            repeats
        };
        rows.push(Row {
            peer_key,
            label: format!("sample chunk {sampler}, batch 1"),
            ms: median(n, &mut || {
                sync(sample_chunk(&unet, scheduler.as_ref(), cond.clone(), &mut rng));
            }),
        });
    }

    let reference = match peer {
        Some(peer) => {
            let preset = serde_json::to_value(preset)?;
            let args = crate::peer::args([
                &"--preset",
                &preset.as_str().unwrap_or_default(),
                &"--action-dim",
                &action_dim,
                &"--cond-dim",
                &cond_dim,
                &"--repeats",
                &repeats,
            ]);
            Some(peer.run("unet_pytorch.py", &args)?)
        }
        None => None,
    };
    println!(
        "UNet {:?} Da={action_dim} G={cond_dim} T={}: {} parameters, burn Flex on CPU, {} threads available",
        config.architecture.down_dims,
        config.horizon,
        unet.num_params(),
        std::thread::available_parallelism().map_or(1, |n| n.get())
    );
    match &reference {
        Some(py) => {
            println!("| measurement | burn ms (median) | PyTorch ms (median) | burn / PyTorch |");
            println!("|---|---|---|---|");
            for row in &rows {
                let theirs = py.get(row.peer_key).and_then(Value::as_f64).unwrap_or(f64::NAN);
                println!(
                    "| {} | {:.2} | {theirs:.2} | {:.2} |",
                    row.label,
                    row.ms,
                    row.ms / theirs
                );
            }
            println!(
                "(PyTorch: {}; the reference has no FiLM cache, so its step time is its forward)",
                py["torch"]
            );
        }
        None => {
            println!("| measurement | burn ms (median) |");
            println!("|---|---|");
            for row in &rows {
                println!("| {} | {:.2} |", row.label, row.ms);
            }
        }
    }
    Ok(())
}
