//! `stereopolicy bench unet`: the diffusion head alone at batch 1 (the UNet forward, the
//! denoising step with the FiLM condition cached, whole DDPM-100 and DDIM-8 sampling loops),
//! optionally beside the reference ConditionalUnet1D in PyTorch (`bench/unet_pytorch.py`), the
//! two sides' rounds interleaved as in `bench latency`; cells are median [p10-p90].

use std::collections::BTreeMap;
use std::time::Instant;

use burn::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use sp_diffusion::{SchedulerConfig, sample_chunk, standard_normal};
use sp_policy::PolicyPreset;

use crate::peer::RoundPeer;
use crate::setup::Spread;
use crate::{Peer, peer};

/// Forward and step timings per round; each sampling loop once.
const STEP_REPEATS: usize = 5;

/// What one `bench unet` run measures.
#[derive(Debug, Clone, Copy)]
pub struct UnetSetup {
    /// The policy preset whose UNet is timed.
    pub preset: PolicyPreset,
    pub action_dim: usize,
    pub cond_dim: usize,
    /// Interleaved rounds.
    pub rounds: usize,
}

/// One row: the peer's key for the same measurement (the reference has no FiLM cache, so its
/// step is its forward), our label and how often it is timed per round.
struct Row {
    peer_key: &'static str,
    label: String,
    per_round: usize,
}

/// `median [p10-p90]` of `samples` and the median, or "-" and NaN.
fn cell(samples: Option<&Vec<f64>>) -> (String, f64) {
    samples
        .and_then(|s| Spread::of(s))
        .map_or(("-".into(), f64::NAN), |s| (s.cell(2), s.median))
}

pub fn run(setup: UnetSetup, peer: Option<&Peer>) -> anyhow::Result<()> {
    let UnetSetup {
        preset,
        action_dim,
        cond_dim,
        rounds,
    } = setup;
    let device = Device::flex();
    let config = preset.unet().config(action_dim, cond_dim, 16);
    let unet = config.init(&device)?;
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let sample = standard_normal([1, config.horizon, action_dim], &device, &mut rng);
    let cond = standard_normal([1, cond_dim], &device, &mut rng);
    let t = Tensor::<1>::from_floats([50.0], &device);
    let cache = unet.prepare_condition(cond.clone());
    let samplers = [SchedulerConfig::ddpm(), SchedulerConfig::ddim(8)]
        .map(|s| s.build().map(|built| (s, built)))
        .into_iter()
        .collect::<Result<Vec<_>, _>>()?;
    let mut rows = vec![
        Row {
            peer_key: "forward",
            label: "forward (uncached), batch 1".into(),
            per_round: STEP_REPEATS,
        },
        Row {
            peer_key: "forward",
            label: "denoising step (FiLM cached), batch 1".into(),
            per_round: STEP_REPEATS,
        },
    ];
    for (sampler, _) in &samplers {
        rows.push(Row {
            peer_key: if sampler.inference_steps > 20 {
                "ddpm-100"
            } else {
                "ddim-8"
            },
            label: format!("sample chunk {sampler}, batch 1"),
            per_round: 1,
        });
    }
    let mut run_row = |i: usize| -> f64 {
        let start = Instant::now();
        match i {
            0 => {
                let _ = unet.forward(sample.clone(), t.clone(), cond.clone()).into_data();
            }
            1 => {
                let _ = unet.forward_cached(sample.clone(), t.clone(), &cache).into_data();
            }
            k => {
                let scheduler = samplers[k - 2].1.as_ref();
                let _ = sample_chunk(&unet, scheduler, cond.clone(), &mut rng).into_data();
            }
        }
        start.elapsed().as_secs_f64() * 1e3
    };

    let mut peer = match peer {
        Some(peer) => {
            let preset = serde_json::to_value(preset)?;
            let args = peer::args([
                &"--interleaved",
                &"--preset",
                &preset.as_str().unwrap_or_default(),
                &"--action-dim",
                &action_dim,
                &"--cond-dim",
                &cond_dim,
                &"--step-repeats",
                &STEP_REPEATS,
            ]);
            Some(RoundPeer::start(peer, "unet_pytorch.py", &args)?)
        }
        None => None,
    };
    for i in 0..rows.len() {
        run_row(i); // warm-up
    }
    let mut ours: Vec<Vec<f64>> = vec![Vec::new(); rows.len()];
    let mut theirs: BTreeMap<String, Vec<f64>> = BTreeMap::new();
    peer::interleave(
        rounds.max(1),
        peer.as_mut(),
        |_| {
            for (i, row) in rows.iter().enumerate() {
                for _ in 0..row.per_round {
                    let ms = run_row(i);
                    ours[i].push(ms);
                }
            }
            Ok(())
        },
        |peer| peer::add_samples(&peer.round()?, &mut theirs),
    )?;
    let info = peer.map(RoundPeer::finish).transpose()?;
    println!(
        "UNet {:?} Da={action_dim} G={cond_dim} T={}: {} parameters, {} on CPU ({} threads); {} interleaved rounds, cells median [p10-p90]",
        config.architecture.down_dims,
        config.horizon,
        unet.num_params(),
        crate::setup::OUR_BUILD,
        rayon::current_num_threads(),
        rounds.max(1),
    );
    match &info {
        Some(py) => {
            println!("| measurement | burn ms | PyTorch ms | burn / PyTorch |\n|---|---|---|---|");
            for (row, samples) in rows.iter().zip(&ours) {
                let (mine, m) = cell(Some(samples));
                let (other, o) = cell(theirs.get(row.peer_key));
                println!("| {} | {mine} | {other} | {:.2} |", row.label, m / o);
            }
            println!(
                "(PyTorch: {}; the reference has no FiLM cache, so its step time is its forward)",
                py["torch"]
            );
        }
        None => {
            println!("| measurement | burn ms |\n|---|---|");
            for (row, samples) in rows.iter().zip(&ours) {
                println!("| {} | {} |", row.label, cell(Some(samples)).0);
            }
        }
    }
    Ok(())
}
