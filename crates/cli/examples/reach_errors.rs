//! Diagnostic: does a `reach` policy read depth? Prints where its first chunk aims relative to
//! the target (`sp_eval::aim`): the median depth and lateral errors in target radii over the
//! held-out seeds. Depth-blind at the default rig: a median depth error near 2.
//!
//!     cargo run --release -p stereopolicy --example reach_errors -- out/demo/stereo/checkpoint [episodes]
#![allow(clippy::unwrap_used)]

use burn::prelude::*;
use sp_diffusion::SchedulerConfig;
use sp_eval::aim::{median_abs, reach_aim_errors};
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
    let errors = reach_aim_errors(&policy, &EnvConfig::new(TaskKind::Reach), episodes, 0).unwrap();
    let within =
        |f: &dyn Fn(&sp_eval::aim::AimError) -> f64| errors.iter().filter(|e| f(e).abs() < 1.0).count();
    println!(
        "{}: {episodes} seeds; first chunk aims inside the target on {}; |depth error| median {:.2} radii ({} within 1), \
         lateral error median {:.2} radii ({} within 1); signed depth error mean {:+.2} radii",
        dir.display(),
        errors.iter().filter(|e| e.inside()).count(),
        median_abs(errors.iter().map(|e| e.depth)),
        within(&|e| e.depth),
        median_abs(errors.iter().map(|e| e.lateral)),
        within(&|e| e.lateral),
        errors.iter().map(|e| e.depth).sum::<f64>() / episodes as f64,
    );
}
