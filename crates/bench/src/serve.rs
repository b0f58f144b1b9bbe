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
use sp_serve::inference::Workers;
use sp_serve::{ObservationMapping, PolicyClient, ServerConfig};
use sp_sim::scene::{EXTERNAL_VIEW, WRIST_VIEW};

use crate::setup::{TRAIN_ACTION_DIM, policy_config, quantile, untrained_policy};

/// A checkpoint (prepared as `serve` prepares it, `DiffusionPolicy::for_inference`, but with its
/// frozen BatchNorms as they are when `keep_batch_norm`), or an untrained StereoPolicy-DP of a preset on one stereo view of (H, W)
/// (latency does not depend on the weights' values).
pub enum PolicySource {
    Checkpoint { dir: PathBuf, keep_batch_norm: bool },
    Untrained { preset: PolicyPreset, size: [usize; 2] },
}

fn policy(source: &PolicySource, device: &Device) -> anyhow::Result<(DiffusionPolicy, String)> {
    match source {
        PolicySource::Checkpoint { dir, keep_batch_norm } => {
            let policy = DiffusionPolicy::load(dir, device)?;
            Ok(match keep_batch_norm {
                true => (
                    policy.without_feature_caches(),
                    format!("{} (BatchNorm kept)", dir.display()),
                ),
                false => (policy.for_inference(), dir.display().to_string()),
            })
        }
        PolicySource::Untrained { preset, size } => {
            let config = policy_config(*preset, EncoderVariant::Stereo, 1, *size, TRAIN_ACTION_DIM);
            let name = format!(
                "untrained {} StereoPolicy-DP, 1 view of {}x{}",
                crate::setup::serde_name(preset),
                size[0],
                size[1]
            );
            Ok((untrained_policy(config, device)?, name))
        }
    }
}

/// What `bench serve` compares: every sampler x server batch limit x client count.
pub struct Grid {
    pub schedulers: Vec<SchedulerConfig>,
    pub clients: Vec<usize>,
    /// The server's `max_batch` values (1: one request at a time).
    pub max_batch: Vec<usize>,
    /// The server's inference worker counts.
    pub workers: Vec<usize>,
}

/// One client's timed requests: (round trip ms, server infer ms) each, and when the first was
/// sent and the last answered.
struct ClientTimes {
    requests: Vec<(f64, f64)>,
    first_sent: Instant,
    last_answered: Instant,
}

pub fn run(source: PolicySource, grid: &Grid, requests: usize, json: Option<PathBuf>) -> anyhow::Result<()> {
    let context = crate::setup::RunContext::start();
    let device = Device::flex();
    let (policy, name) = policy(&source, &device)?;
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
        "policy server round trip on loopback: {name}; {requests} timed requests per client after 2 warm-up, each a new frame of a chunked client (Ta 8 >= To 2: every history frame is new); {}; {} threads available",
        crate::machine::describe(),
        std::thread::available_parallelism().map_or(1, |n| n.get())
    );
    println!(
        "| sampler | workers | max batch | clients | median ms | p90 ms | p99 ms | server infer ms (median) | replies/s |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    let mut rows = Vec::new();
    for scheduler in &grid.schedulers {
        let served = policy.clone().with_scheduler(scheduler.clone())?;
        let servers = grid
            .workers
            .iter()
            .flat_map(|&w| grid.max_batch.iter().map(move |&b| (w, b)));
        for (workers, max_batch) in servers {
            let server = sp_serve::spawn(
                served.clone(),
                mapping.clone(),
                ServerConfig {
                    port: 0,
                    workers: Workers {
                        threads: workers,
                        max_batch,
                    },
                    ..ServerConfig::default()
                },
            )?;
            let url = format!("ws://{}", server.addr);
            for &n in &grid.clients {
                let times = clients(&url, &mapping, &step, n, requests)?;
                let mut round_trips: Vec<f64> = times
                    .iter()
                    .flat_map(|c| c.requests.iter().map(|t| t.0))
                    .collect();
                let mut infer: Vec<f64> = times
                    .iter()
                    .flat_map(|c| c.requests.iter().map(|t| t.1))
                    .collect();
                round_trips.sort_by(f64::total_cmp);
                infer.sort_by(f64::total_cmp);
                let start = times.iter().map(|c| c.first_sent).min();
                let end = times.iter().map(|c| c.last_answered).max();
                let wall = match (start, end) {
                    (Some(start), Some(end)) => end.duration_since(start).as_secs_f64(),
                    _ => f64::NAN,
                };
                let replies_per_s = round_trips.len() as f64 / wall;
                let [median, p90, p99] = [0.5, 0.9, 0.99].map(|q| quantile(&round_trips, q));
                let infer_median = quantile(&infer, 0.5);
                println!(
                    "| {} | {workers} | {max_batch} | {n} | {median:.1} | {p90:.1} | {p99:.1} | {infer_median:.1} | {replies_per_s:.1} |",
                    scheduler.label(),
                );
                rows.push(serde_json::json!({
                    "sampler": scheduler.label(),
                    "workers": workers,
                    "max_batch": max_batch,
                    "clients": n,
                    "round_trip_ms": {"median": median, "p90": p90, "p99": p99},
                    "server_infer_ms_median": infer_median,
                    "replies_per_s": replies_per_s,
                }));
            }
        }
    }
    if let Some(path) = json {
        let report = serde_json::json!({"bench": "serve", "policy": name, "requests_per_client": requests, "rows": rows});
        crate::setup::write_report(&path, &report, &context)?;
    }
    Ok(())
}

/// `n` clients on their own threads, each sending `requests` timed observations back to back
/// (after 2 untimed), each with its own seed.
fn clients(
    url: &str,
    mapping: &ObservationMapping,
    step: &StepInputs,
    n: usize,
    requests: usize,
) -> anyhow::Result<Vec<ClientTimes>> {
    let threads: Vec<_> = (0..n)
        .map(|c| {
            let (url, message) = (
                url.to_string(),
                mapping.message(std::slice::from_ref(step), Some(c as u64)),
            );
            std::thread::spawn(move || -> anyhow::Result<ClientTimes> {
                let mut client = PolicyClient::connect(&url, None)?;
                for _ in 0..2 {
                    client.infer(&message)?;
                }
                let first_sent = Instant::now();
                let requests = (0..requests)
                    .map(|_| {
                        let sent = Instant::now();
                        let reply = client.infer(&message)?;
                        Ok((sent.elapsed().as_secs_f64() * 1e3, reply.infer_ms))
                    })
                    .collect::<anyhow::Result<Vec<_>>>()?;
                Ok(ClientTimes {
                    requests,
                    first_sent,
                    last_answered: Instant::now(),
                })
            })
        })
        .collect();
    threads
        .into_iter()
        .map(|thread| {
            thread
                .join()
                .map_err(|_| anyhow::anyhow!("a client thread panicked"))?
        })
        .collect()
}
