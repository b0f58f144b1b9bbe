//! What every policy bench shares: the benchmarked dimensions, untrained policies of a preset,
//! random observations, and medians of repeated timings.

use burn::prelude::*;
use burn::tensor::Distribution;
use sp_policy::encoder::EncoderVariant;
use sp_policy::{
    DataShape, DiffusionPolicy, LinearNormalizer, ObsBatch, PolicyConfig, PolicyPreset, ViewFrames,
};

/// Ds of every benchmarked policy (the PyTorch peer uses the same).
pub const STATE_DIM: usize = 10;
/// Da of the training benches (the PyTorch peer uses the same).
pub const TRAIN_ACTION_DIM: usize = 10;
/// Da of the latency bench: the paper's setup (table 4).
pub const LATENCY_ACTION_DIM: usize = 7;

/// The preset's policy of `variant` for `views` stereo views of `size`, Ds [`STATE_DIM`].
pub fn policy_config(
    preset: PolicyPreset,
    variant: EncoderVariant,
    views: usize,
    size: [usize; 2],
    action_dim: usize,
) -> PolicyConfig {
    let shape = DataShape {
        views,
        image_size: size,
        state_dim: STATE_DIM,
        action_dim,
    };
    PolicyConfig::preset(preset, variant, shape)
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
                depth: None,
            })
            .collect(),
        state: Tensor::random([batch, 2, state_dim], Distribution::Uniform(-1.0, 1.0), device),
    }
}

/// The value at quantile `q` of sorted `values` (nearest rank).
pub fn quantile(sorted: &[f64], q: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

/// Median and spread (p10-p90) of one side's timings, as every bench reports them.
#[derive(Debug, Clone, Copy)]
pub struct Spread {
    pub median: f64,
    pub p10: f64,
    pub p90: f64,
}

impl Spread {
    /// None for no samples.
    pub fn of(samples: &[f64]) -> Option<Self> {
        if samples.is_empty() {
            return None;
        }
        let mut sorted = samples.to_vec();
        sorted.sort_by(f64::total_cmp);
        Some(Self {
            median: quantile(&sorted, 0.5),
            p10: quantile(&sorted, 0.1),
            p90: quantile(&sorted, 0.9),
        })
    }

    /// `median [p10-p90]` with `decimals` digits.
    pub fn cell(self, decimals: usize) -> String {
        format!(
            "{:.d$} [{:.d$}-{:.d$}]",
            self.median,
            self.p10,
            self.p90,
            d = decimals
        )
    }

    /// The spread and its samples, in milliseconds.
    pub fn to_json(self, samples: &[f64]) -> serde_json::Value {
        serde_json::json!({"median_ms": self.median, "p10_ms": self.p10, "p90_ms": self.p90, "samples_ms": samples})
    }
}

/// The median of `values` (upper median for even counts).
pub fn median(values: impl IntoIterator<Item = f64>) -> f64 {
    let mut v: Vec<f64> = values.into_iter().collect();
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
}

/// The commit of the binary running the benches (set once by it), recorded in every bench JSON.
static COMMIT: std::sync::OnceLock<String> = std::sync::OnceLock::new();

/// Records `commit` (the binary's build commit) for every report this process writes.
pub fn set_commit(commit: &str) {
    let _ = COMMIT.set(commit.to_string());
}

/// What our side of every bench runs on.
pub const OUR_BUILD: &str = "burn 0.22.1, Flex backend (simd, rayon), f32";

/// Where and when a bench ran: the machine, and its load when the bench started.
#[derive(Debug, Clone)]
pub struct RunContext {
    cpu: String,
    load_at_start: Option<f64>,
}

impl RunContext {
    /// Taken as a bench starts.
    pub fn start() -> Self {
        Self {
            cpu: crate::machine::describe(),
            load_at_start: crate::machine::load_average(),
        }
    }

    /// The machine (CPU, kernel flags, memory), the 1-minute load average at the start and now,
    /// and what our side ran on (burn's backend and threads).
    fn to_json(&self) -> serde_json::Value {
        serde_json::json!({
            "cpu": self.cpu,
            "kernel_flags": crate::machine::kernel_flags(),
            "memory_gib": crate::machine::memory_gib(),
            "load_average_start": self.load_at_start,
            "load_average_end": crate::machine::load_average(),
            "rayon_threads": rayon::current_num_threads(),
            "ours": OUR_BUILD,
            "commit": COMMIT.get(),
        })
    }
}

/// Writes a bench report as pretty JSON to `path`, with the machine it ran on (`machine`).
pub fn write_report(
    path: &std::path::Path,
    report: &serde_json::Value,
    context: &RunContext,
) -> anyhow::Result<()> {
    use anyhow::Context;
    let mut report = report.clone();
    if let Some(map) = report.as_object_mut() {
        map.insert("machine".into(), context.to_json());
    }
    std::fs::write(path, serde_json::to_string_pretty(&report)?)
        .with_context(|| format!("writing {}", path.display()))
}

/// The serde (command-line) name of a unit variant: `multi-view`, `cpu-small`.
pub fn serde_name(value: &impl serde::Serialize) -> String {
    serde_json::to_value(value)
        .ok()
        .and_then(|v| v.as_str().map(str::to_string))
        .unwrap_or_default()
}
