//! Diagnostic: where does a `reach` policy's first chunk end, relative to the target? For each
//! held-out seed, samples one chunk from the first observation and compares its last action
//! (step T-1: where the policy means to end up; the expert arrives within the chunk) with the
//! target in the left camera's frame: depth error (along the optical axis) and lateral error
//! (across it), both in target radii. A policy
//! that reads depth has small depth errors; a depth-blind one has depth errors spread over the
//! +-0.2 m interval and small lateral ones.
//!
//!     cargo run --release -p stereopolicy --example reach_errors -- out/demo/stereo/checkpoint [episodes]
#![allow(clippy::unwrap_used)]

use burn::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use sp_diffusion::SchedulerConfig;
use sp_policy::{DiffusionPolicy, ObsHistory, StepInputs, ViewImages};
use sp_sim::rig::{dot, sub};
use sp_sim::tasks::body_position;
use sp_sim::{Env, EnvConfig, TaskKind};

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let dir = std::path::PathBuf::from(&args[1]);
    let episodes: u64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(50);
    let policy = DiffusionPolicy::load(&dir, &Device::flex())
        .unwrap()
        .with_scheduler(SchedulerConfig::ddim(16))
        .unwrap();
    let config = EnvConfig::new(TaskKind::Reach);
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let (mut depth_err, mut lateral_err, mut signed) = (Vec::new(), Vec::new(), Vec::new());
    let mut inside = 0;
    let mut env: Option<Env> = None;
    for seed in 0..episodes {
        let mut e = Env::next(env.take(), &config, sp_eval::EVAL_SEED_BASE + seed).unwrap();
        let obs = e.observe().unwrap();
        let mut history = ObsHistory::new(policy.config().obs_steps);
        history.push(StepInputs {
            views: obs
                .frames
                .iter()
                .map(|f| ViewImages {
                    left: f.left.rgb.clone(),
                    right: Some(f.right.rgb.clone()),
                })
                .collect(),
            state: obs.state.to_vec(),
        });
        let chunk = policy
            .sample(&history.batch([64, 64], &Device::flex()), &mut rng)
            .unwrap();
        let [_, t, da] = chunk.dims();
        let values = chunk.into_data().try_to_vec::<f32>().unwrap();
        let last = &values[(t - 1) * da..t * da];
        let command = [last[0] as f64, last[1] as f64, last[2] as f64];
        let target = body_position(e.data_mut(), "target");
        let cam = e.rig().left;
        let forward = cam.forward();
        // The target's radius is its z-depth times the task's angular radius.
        let radius = sp_sim::tasks::Reach::default().angular_radius * dot(sub(target, cam.position), forward);
        let d = sub(command, target);
        let along = dot(d, forward);
        let lateral = (dot(d, d) - along * along).max(0.0).sqrt();
        depth_err.push(along.abs() / radius);
        signed.push(along / radius);
        lateral_err.push(lateral / radius);
        if dot(d, d).sqrt() < radius {
            inside += 1;
        }
        env = Some(e);
    }
    let n = episodes as usize;
    let within = |v: &[f64]| v.iter().filter(|&&x| x < 1.0).count();
    println!(
        "{}: {n} seeds; last action of the first chunk inside the target {inside}/{n}; \
         |depth error| median {:.2} radii ({} within 1), lateral error median {:.2} radii ({} within 1); \
         signed depth error mean {:+.2} radii",
        dir.display(),
        median(depth_err.clone()),
        within(&depth_err),
        median(lateral_err.clone()),
        within(&lateral_err),
        signed.iter().sum::<f64>() / n as f64,
    );
}
