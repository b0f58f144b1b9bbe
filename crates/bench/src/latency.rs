//! `stereopolicy bench latency`: inference latency in the paper's setup (table 4): batch 1,
//! To 2, T 16, Da 7, one external and one wrist stereo view at 84x84, `paper` presets. Rows:
//! observation encoding, one denoising step (UNet forward with the FiLM condition cached), end
//! to end with DDPM-100, DDIM-16 and DDIM-8, and the control step of a client that asks at every
//! step (`act` on a history whose previous frame's features are kept: one new frame encoded, then
//! DDIM-16), which the reference code does not have (it re-encodes the whole history: its
//! end-to-end row). Chunked rollouts (Ta >= To, as `eval`) see every frame new: their request is
//! the end-to-end row.
//!
//! With `--pytorch PYTHON`, bench/policy_pytorch.py builds the same policies in a process of its
//! own and the two sides are timed in interleaved rounds (the peer's round, then ours; the next
//! round the other way round), so that load on this noisy machine hits both alike. Each side's
//! median and spread (p10-p90) are shown, and the ratio of medians. A sanity row sets each side's
//! denoising step against the weight-bandwidth floor (the bytes of UNet weights a cached step
//! reads over the memory read bandwidth, measured here); a peer more than 2x above it is not
//! PyTorch at its known speed, and the table says so.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::bail;
use burn::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde_json::{Value, json};
use sp_diffusion::{FilmCache, SchedulerConfig, standard_normal};
use sp_policy::encoder::EncoderVariant;
use sp_policy::{DiffusionPolicy, ObsBatch, ObsHistory, PolicyPreset, StepInputs, ViewImages, count_params};

use crate::device::DeviceChoice;
use crate::peer::RoundPeer;
use crate::setup::{
    LATENCY_ACTION_DIM, STATE_DIM, Spread, policy_config, random_observation, serde_name as name,
    untrained_policy,
};
use crate::{Peer, machine, peer};

/// The paper's setup: an external and a wrist stereo view.
const VIEWS: usize = 2;
/// Times the denoising step is timed per round (it is short); every other row once.
const STEP_REPEATS: usize = 5;
/// A peer whose denoising step is more than this many times the bandwidth floor is suspect.
const SUSPECT_FACTOR: f64 = 2.0;

/// What one `bench latency` run measures.
#[derive(Debug, Clone)]
pub struct LatencySetup {
    pub variants: Vec<EncoderVariant>,
    pub preset: PolicyPreset,
    pub size: [usize; 2],
    /// Interleaved rounds; each times every row once (the denoising step [`STEP_REPEATS`] times).
    pub rounds: usize,
    /// End-to-end samplers to time.
    pub samplers: Vec<SchedulerConfig>,
    pub device: DeviceChoice,
}

/// One measured row: the key the peer uses too (`stereo/step`) and its label.
#[derive(Debug, Clone)]
struct RowKey {
    key: String,
    label: String,
}

enum Measure {
    Encode,
    Step,
    /// The step as the reference code runs it: FiLM's observation half recomputed.
    StepUncached,
    Sample(usize),
    /// `act` with one new frame on a history that keeps the previous one's features.
    ControlStep,
}

/// One variant of our policy, ready to time.
struct OurVariant {
    name: String,
    policy: DiffusionPolicy,
    samplers: Vec<(String, DiffusionPolicy)>,
    obs: ObsBatch,
    cond: Tensor<2>,
    cache: FilmCache,
    x: Tensor<3>,
    t: Tensor<1>,
    rng: ChaCha8Rng,
    /// The control-step sampler (DDIM-16) and its episode's history.
    control: (DiffusionPolicy, ObsHistory),
    frame: u8,
}

/// A random control step (u8 stereo images of `size` for every view, a state of `STATE_DIM`).
fn random_step(size: [usize; 2], seed: u8) -> StepInputs {
    let n = size[0] * size[1] * 3;
    let image = |offset: u8| {
        (0..n)
            .map(|i| {
                (i as u8)
                    .wrapping_mul(13)
                    .wrapping_add(seed.wrapping_mul(29).wrapping_add(offset))
            })
            .collect()
    };
    StepInputs {
        views: (0..VIEWS)
            .map(|v| ViewImages {
                left: image(v as u8),
                right: Some(image(v as u8 + 7)),
                depth: None,
            })
            .collect(),
        state: (0..STATE_DIM).map(|d| 0.1 * d as f32 - 0.3).collect(),
    }
}

impl OurVariant {
    fn build(variant: EncoderVariant, setup: &LatencySetup, device: &Device) -> anyhow::Result<Self> {
        let config = policy_config(setup.preset, variant, VIEWS, setup.size, LATENCY_ACTION_DIM);
        let horizon = config.horizon;
        let policy = untrained_policy(config, device)?;
        let obs = random_observation(1, VIEWS, STATE_DIM, setup.size, device);
        let cond = policy.global_condition(&obs)?;
        let cache = policy.unet.prepare_condition(cond.clone());
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let x = standard_normal([1, horizon, LATENCY_ACTION_DIM], device, &mut rng);
        let samplers = setup
            .samplers
            .iter()
            .map(|s| Ok((s.label(), policy.clone().with_scheduler(s.clone())?)))
            .collect::<anyhow::Result<_>>()?;
        let control = {
            let sampler = policy.clone().with_scheduler(SchedulerConfig::ddim(16))?;
            let mut history = ObsHistory::new(sampler.config().obs_steps);
            history.push(random_step(setup.size, 0));
            // The previous frame's features are kept from here on.
            sampler.act(&mut history, &mut rng)?;
            (sampler, history)
        };
        Ok(Self {
            name: name(&variant),
            policy,
            samplers,
            obs,
            cond,
            cache,
            x,
            t: Tensor::<1>::from_floats([50.0], device),
            rng,
            control,
            frame: 1,
        })
    }

    fn rows(&self) -> Vec<(RowKey, Measure)> {
        let row = |key: &str, label: &str| RowKey {
            key: format!("{}/{key}", self.name),
            label: format!("{}: {label}", self.name),
        };
        let mut rows = vec![
            (row("encode", "observation encoding"), Measure::Encode),
            (row("step", "one denoising step"), Measure::Step),
            (
                row(
                    "step-uncached",
                    "one UNet forward, FiLM not cached (the reference code's step)",
                ),
                Measure::StepUncached,
            ),
        ];
        for (i, (label, _)) in self.samplers.iter().enumerate() {
            rows.push((row(label, &format!("end to end, {label}")), Measure::Sample(i)));
        }
        rows.push((
            row(
                "control-step-ddim-16",
                "request every control step, ddim-16: one new frame encoded (chunked rollouts: the end-to-end row)",
            ),
            Measure::ControlStep,
        ));
        rows
    }

    /// Milliseconds of one run of `measure`, the result read back to the host.
    fn time(&mut self, measure: &Measure) -> f64 {
        let start = Instant::now();
        match measure {
            Measure::Encode => {
                let _ = self.policy.global_condition(&self.obs).map(|c| c.into_data());
            }
            Measure::Step => {
                let _ = self
                    .policy
                    .unet
                    .forward_cached(self.x.clone(), self.t.clone(), &self.cache)
                    .into_data();
            }
            Measure::StepUncached => {
                let _ = self
                    .policy
                    .unet
                    .forward(self.x.clone(), self.t.clone(), self.cond.clone())
                    .into_data();
            }
            Measure::Sample(i) => {
                let _ = self.samplers[*i]
                    .1
                    .sample(&self.obs, &mut self.rng)
                    .map(|a| a.into_data());
            }
            Measure::ControlStep => {
                let (size, frame) = (self.obs_size(), self.frame);
                self.frame = self.frame.wrapping_add(1);
                let (sampler, history) = &mut self.control;
                history.push(random_step(size, frame));
                let _ = sampler.act(history, &mut self.rng);
            }
        }
        start.elapsed().as_secs_f64() * 1e3
    }

    /// (H, W) of the observation's images.
    fn obs_size(&self) -> [usize; 2] {
        let [_, _, _, h, w] = self.obs.views[0].left.dims();
        [h, w]
    }

    /// One round: every row once, the step [`STEP_REPEATS`] times.
    fn round(&mut self, samples: &mut BTreeMap<String, Vec<f64>>) {
        for (row, measure) in self.rows() {
            let n = if matches!(measure, Measure::Step | Measure::StepUncached) {
                STEP_REPEATS
            } else {
                1
            };
            for _ in 0..n {
                let ms = self.time(&measure);
                samples.entry(row.key.clone()).or_default().push(ms);
            }
        }
    }

    /// Bytes of UNet weights one cached denoising step reads.
    fn step_weight_bytes(&self) -> usize {
        self.policy.unet.params_read_per_cached_step() * std::mem::size_of::<f32>()
    }
}

/// The peer in interleaved mode, its policies built and warmed up.
fn start_peer(peer: &Peer, setup: &LatencySetup) -> anyhow::Result<RoundPeer> {
    if setup.preset != PolicyPreset::Paper || setup.size != [84, 84] {
        bail!("the PyTorch peer measures the paper setup only (--preset paper, 84x84 images)");
    }
    let variants: Vec<String> = setup.variants.iter().map(name).collect();
    let rows: Vec<String> = ["encode", "step", "step-uncached"]
        .into_iter()
        .map(str::to_string)
        .chain(setup.samplers.iter().map(SchedulerConfig::label))
        .collect();
    let args = peer::args([
        &"latency",
        &"--interleaved",
        &"--variants",
        &variants.join(","),
        &"--step-repeats",
        &STEP_REPEATS,
        &"--rows",
        &rows.join(","),
        &"--device",
        &setup.device.pytorch_device(),
    ]);
    RoundPeer::start(peer, peer::POLICY_SCRIPT, &args)
}

pub fn run(setup: &LatencySetup, peer: Option<&Peer>, json_out: Option<PathBuf>) -> anyhow::Result<()> {
    let context = crate::setup::RunContext::start();
    let device = setup.device.device()?;
    println!(
        "inference latency: batch 1, To 2, T 16, Da {LATENCY_ACTION_DIM}, {VIEWS} stereo views of {}x{}, preset {}; {} on {} ({} threads); {} interleaved rounds",
        setup.size[0],
        setup.size[1],
        name(&setup.preset),
        crate::setup::OUR_BUILD,
        setup.device.name(),
        rayon::current_num_threads(),
        setup.rounds,
    );
    let mut ours = setup
        .variants
        .iter()
        .map(|&v| OurVariant::build(v, setup, &device))
        .collect::<anyhow::Result<Vec<_>>>()?;
    let mut peer = peer.map(|p| start_peer(p, setup)).transpose()?;
    // Warm-up: every row once on our side (the peer warms up before it says it is ready).
    let mut discarded = BTreeMap::new();
    for variant in &mut ours {
        variant.round(&mut discarded);
    }
    let bandwidth = machine::read_bandwidth_gbs(5);
    let (mut our_samples, mut peer_samples) = (BTreeMap::new(), BTreeMap::new());
    peer::interleave(
        setup.rounds,
        peer.as_mut(),
        |round| {
            for variant in &mut ours {
                variant.round(&mut our_samples);
            }
            eprintln!("round {}/{} done", round + 1, setup.rounds);
            Ok(())
        },
        |peer| peer::add_samples(&peer.round()?, &mut peer_samples),
    )?;
    let peer_info = peer.map(RoundPeer::finish).transpose()?;

    match &peer_info {
        Some(py) => println!(
            "(PyTorch {} on {}, {} threads; cells: median [p10-p90] over {} rounds)\n| measurement | burn ms | PyTorch ms | burn / PyTorch |\n|---|---|---|---|",
            py["torch"], py["device"], py["threads"], setup.rounds
        ),
        None => println!("| measurement | median ms [p10-p90] |\n|---|---|"),
    }
    let mut rows_json = serde_json::Map::new();
    let empty = Vec::new();
    for variant in &ours {
        for (row, _) in variant.rows() {
            let mine = our_samples.get(&row.key).unwrap_or(&empty);
            let theirs = peer_samples.get(&row.key).unwrap_or(&empty);
            let (Some(a), b) = (Spread::of(mine), Spread::of(theirs)) else {
                continue;
            };
            match (&peer_info, b) {
                (Some(_), Some(b)) => println!(
                    "| {} | {} | {} | {:.2} |",
                    row.label,
                    a.cell(1),
                    b.cell(1),
                    a.median / b.median
                ),
                (Some(_), None) => println!("| {} | {} | (not measured) | |", row.label, a.cell(1)),
                (None, _) => println!("| {} | {} |", row.label, a.cell(1)),
            }
            rows_json.insert(
                row.key.clone(),
                json!({"burn": a.to_json(mine), "pytorch": b.map(|b| b.to_json(theirs))}),
            );
        }
    }
    // The sanity rows: each side's step against the weight-bandwidth floor.
    let mut floors = serde_json::Map::new();
    let mut suspect = false;
    for variant in &ours {
        let bytes = variant.step_weight_bytes();
        let floor_ms = bytes as f64 / (bandwidth * 1e9) * 1e3;
        let key = format!("{}/step", variant.name);
        let ratio = |samples: &BTreeMap<String, Vec<f64>>| {
            samples
                .get(&key)
                .and_then(|s| Spread::of(s))
                .map(|s| s.median / floor_ms)
        };
        let (mine, theirs) = (ratio(&our_samples), ratio(&peer_samples));
        // Far above the floor is a property of PyTorch on this CPU when the original reference
        // UNet (uncached: the reference code's own forward) runs as slowly in the same process;
        // otherwise the peer's mirror is not PyTorch at its speed.
        let median = |samples: &BTreeMap<String, Vec<f64>>, key: &str| {
            samples.get(key).and_then(|s| Spread::of(s)).map(|s| s.median)
        };
        let reference = median(&peer_samples, &format!("{}/step-uncached", variant.name));
        let peer_step = median(&peer_samples, &key);
        let reference_as_slow = matches!((reference, peer_step), (Some(r), Some(p)) if p <= 1.25 * r);
        let peer_suspect = theirs.is_some_and(|r| r > SUSPECT_FACTOR) && !reference_as_slow;
        suspect |= peer_suspect;
        let verdict = match (theirs, peer_suspect) {
            (Some(_), true) => {
                " SUSPECT: far from the floor and slower than the reference UNet's own forward |".to_string()
            }
            (Some(r), false) if r > SUSPECT_FACTOR => format!(
                " PyTorch itself runs this way here: the reference UNet's forward takes {:.1} ms |",
                reference.unwrap_or(f64::NAN)
            ),
            _ => String::new(),
        };
        println!(
            "| {}: step / weight-bandwidth floor ({:.0} MB at {bandwidth:.1} GB/s = {floor_ms:.1} ms) | {:.2}x | {} |{verdict}",
            variant.name,
            bytes as f64 / 1e6,
            mine.unwrap_or(f64::NAN),
            theirs.map_or_else(|| "-".into(), |r| format!("{r:.2}x")),
        );
        floors.insert(
            key,
            json!({"weight_bytes": bytes, "floor_ms": floor_ms, "burn_over_floor": mine, "pytorch_over_floor": theirs, "pytorch_reference_forward_ms": reference, "pytorch_suspect": peer_suspect}),
        );
    }
    if suspect {
        eprintln!(
            "warning: the PyTorch peer's denoising step is more than {SUSPECT_FACTOR}x the weight-bandwidth floor and slower than the reference UNet's own forward: its ratios are not against PyTorch at its speed"
        );
    }
    let params: serde_json::Map<String, Value> = ours
        .iter()
        .map(|v| Ok((v.name.clone(), serde_json::to_value(count_params(&v.policy))?)))
        .collect::<anyhow::Result<_>>()?;
    if let Some(path) = json_out {
        let report = json!({
            "device": setup.device,
            "rounds": setup.rounds,
            "step_repeats_per_round": STEP_REPEATS,
            "read_bandwidth_gbs": bandwidth,
            "rows": rows_json,
            "bandwidth_floor": floors,
            "params": params,
            "pytorch": peer_info,
        });
        crate::setup::write_report(&path, &report, &context)?;
    }
    Ok(())
}
