//! Diagnostic: does a `reach` policy read depth? Prints where its first chunk aims relative to
//! the target (`sp_eval::first_chunk`): the median depth and lateral errors in target radii over
//! the held-out seeds. Depth-blind at the default rig: a median depth error near 2.
//!
//!     cargo run --release -p stereopolicy --example reach_errors -- out/demo/stereo/checkpoint [episodes]
#![allow(clippy::unwrap_used)]

use burn::prelude::*;
use sp_diffusion::SchedulerConfig;
use sp_eval::first_chunk::{first_chunk_aims, median_abs};
use sp_policy::DiffusionPolicy;
use sp_sim::{EnvConfig, TaskKind};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let dir = std::path::PathBuf::from(&args[1]);
    let episodes: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(50);
    let policy = DiffusionPolicy::load(&dir, &Device::flex())
        .unwrap()
        .with_scheduler(SchedulerConfig::ddim(16))
        .unwrap();
    let aims = first_chunk_aims(&policy, &EnvConfig::new(TaskKind::Reach), episodes, 0).unwrap();
    let metric = |name: &'static str| aims.iter().map(move |a| a.metrics[name]);
    let within = |name: &'static str| metric(name).filter(|e| e.abs() < 1.0).count();
    let inside = aims
        .iter()
        .filter(|a| a.metrics["depth"].hypot(a.metrics["lateral"]) < 1.0)
        .count();
    let medians = median_abs(&aims);
    println!(
        "{}: {episodes} seeds; first chunk aims inside the target on {inside}; |depth error| median {:.2} radii ({} within 1), \
         lateral error median {:.2} radii ({} within 1); signed depth error mean {:+.2} radii",
        dir.display(),
        medians["depth"],
        within("depth"),
        medians["lateral"],
        within("lateral"),
        metric("depth").sum::<f64>() / episodes as f64,
    );
}
