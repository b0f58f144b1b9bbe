//! `stereopolicy bench serve`: round-trip latency of the policy server on loopback, with 1 or
//! more clients sending observations back to back (each waits for its reply, as robots do).

use std::path::PathBuf;
use std::time::Instant;

use burn::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sp_diffusion::SchedulerConfig;
use sp_policy::encoder::EncoderVariant;
use sp_policy::{DiffusionPolicy, PolicyPreset, StepInputs, ViewImages};
use sp_serve::{ObservationMapping, PolicyClient, ServerConfig};
use sp_sim::scene::{EXTERNAL_VIEW, WRIST_VIEW};

use crate::setup::{TRAIN_ACTION_DIM, policy_config, quantile, untrained_policy};

/// A checkpoint, or an untrained cpu-small StereoPolicy-DP on one 64x64 view (latency does not
/// depend on the weights' values).
fn policy(checkpoint: Option<&PathBuf>, device: &Device) -> anyhow::Result<(DiffusionPolicy, String)> {
    if let Some(dir) = checkpoint {
        return Ok((DiffusionPolicy::load(dir, device)?, dir.display().to_string()));
    }
    let config = policy_config(
        PolicyPreset::CpuSmall,
        EncoderVariant::Stereo,
        1,
        [64, 64],
        TRAIN_ACTION_DIM,
    );
    let policy = untrained_policy(config, device)?;
    Ok((
        policy,
        "untrained cpu-small StereoPolicy-DP, 1 view of 64x64".into(),
    ))
}

pub fn run(
    checkpoint: Option<PathBuf>,
    schedulers: &[SchedulerConfig],
    clients: &[usize],
    requests: usize,
) -> anyhow::Result<()> {
    let device = Device::flex();
    let (policy, name) = policy(checkpoint.as_ref(), &device)?;
    let cameras = [EXTERNAL_VIEW.to_string(), WRIST_VIEW.to_string()];
    let mapping = ObservationMapping::for_policy(&policy, &cameras)?;
    let [h, w] = mapping.image_size;
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut image = || (0..h * w * 3).map(|_| rng.random::<u8>()).collect::<Vec<u8>>();
    let step = StepInputs {
        views: mapping
            .cameras
            .iter()
            .map(|_| ViewImages {
                left: image(),
                right: mapping.stereo.then(&mut image),
                depth: None,
            })
            .collect(),
        state: vec![0.0; mapping.state_dim],
    };
    println!(
        "policy server round trip on loopback: {name}; {requests} requests per client after 2 warm-up; {} threads available",
        std::thread::available_parallelism().map_or(1, |n| n.get())
    );
    println!("| sampler | clients | median ms | p90 ms | p99 ms | server infer ms (median) | replies/s |");
    println!("|---|---|---|---|---|---|---|");
    for scheduler in schedulers {
        let served = policy.clone().with_scheduler(scheduler.clone())?;
        let server = sp_serve::spawn(
            served,
            mapping.clone(),
            ServerConfig {
                port: 0,
                ..ServerConfig::default()
            },
        )?;
        let url = format!("ws://{}", server.addr);
        for &n in clients {
            let started = Instant::now();
            let threads: Vec<_> = (0..n)
                .map(|c| {
                    let (url, message) = (
                        url.clone(),
                        mapping.message(std::slice::from_ref(&step), Some(c as u64)),
                    );
                    std::thread::spawn(move || -> anyhow::Result<Vec<(f64, f64)>> {
                        let mut client = PolicyClient::connect(&url, None)?;
                        for _ in 0..2 {
                            client.infer(&message)?;
                        }
                        (0..requests)
                            .map(|_| {
                                let sent = Instant::now();
                                let reply = client.infer(&message)?;
                                Ok((sent.elapsed().as_secs_f64() * 1e3, reply.infer_ms))
                            })
                            .collect()
                    })
                })
                .collect();
            let mut round_trips = Vec::new();
            let mut infer = Vec::new();
            for thread in threads {
                let times = thread
                    .join()
                    .map_err(|_| anyhow::anyhow!("a client thread panicked"))??;
                round_trips.extend(times.iter().map(|t| t.0));
                infer.extend(times.iter().map(|t| t.1));
            }
            let wall = started.elapsed().as_secs_f64();
            round_trips.sort_by(f64::total_cmp);
            infer.sort_by(f64::total_cmp);
            println!(
                "| {} | {n} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} |",
                scheduler.label(),
                quantile(&round_trips, 0.5),
                quantile(&round_trips, 0.9),
                quantile(&round_trips, 0.99),
                quantile(&infer, 0.5),
                (n * (requests + 2)) as f64 / wall
            );
        }
    }
    Ok(())
}
