//! The benchmark tasks end to end in MuJoCo: the experts succeed (reach, pick-place), the cameras
//! see the reach target where the rig's geometry puts it (with the disparity of its depth), and
//! rendered depth agrees with ray casting.
#![allow(clippy::unwrap_used)] // a failing unwrap is a failing test

use sp_sim::render::ray_depth_and_segmentation;
use sp_sim::{Env, EnvConfig, TaskKind};

fn config() -> EnvConfig {
    let mut c = EnvConfig::new(TaskKind::Reach);
    c.depth = true;
    c
}

/// Rolls the expert out; returns (success, steps).
fn expert_episode(env: &mut Env) -> (bool, usize) {
    for step in 1..=env.max_steps() {
        let action = env.expert_action();
        let out = env.step(&action).unwrap();
        if out.done {
            return (out.success, step);
        }
    }
    (false, env.max_steps())
}

#[test]
fn the_expert_reaches_the_target_on_every_seed() {
    let mut steps = Vec::new();
    for seed in 0..20 {
        let mut env = Env::new(&config(), seed).unwrap();
        if !env.can_render() {
            eprintln!("SKIPPED: no EGL renderer on this machine");
            return;
        }
        let (success, n) = expert_episode(&mut env);
        assert!(success, "seed {seed}: the expert failed in {n} steps");
        steps.push(n);
    }
    eprintln!("expert steps to success: {steps:?}");
}

/// Red pixels' centroid (u, v) of an RGB image.
fn red_centroid(rgb: &[u8], width: usize) -> Option<(f64, f64)> {
    let (mut su, mut sv, mut n) = (0.0, 0.0, 0.0);
    for (i, p) in rgb.chunks_exact(3).enumerate() {
        if p[0] > 150 && p[1] < 90 && p[2] < 90 {
            su += (i % width) as f64 + 0.5;
            sv += (i / width) as f64 + 0.5;
            n += 1.0;
        }
    }
    (n > 3.0).then(|| (su / n, sv / n))
}

#[test]
fn cameras_see_the_target_with_the_disparity_of_its_depth() {
    let mut env = Env::new(&config(), 3).unwrap();
    if !env.can_render() {
        eprintln!("SKIPPED: no EGL renderer on this machine");
        return;
    }
    let obs = env.observe().unwrap();
    let frame = &obs.frames[0];
    let rig = *env.rig();
    let k = rig.intrinsics;
    let target = sp_sim::tasks::body_position(env.data_mut(), "target");
    let [u, v, z] = rig.left.project(&k, target);
    let (ul, vl) = red_centroid(&frame.left.rgb, k.width).unwrap();
    let (ur, vr) = red_centroid(&frame.right.rgb, k.width).unwrap();
    eprintln!(
        "target projected ({u:.1}, {v:.1}) z {z:.3}; seen left ({ul:.1}, {vl:.1}) right ({ur:.1}, {vr:.1})"
    );
    // The checker texture makes the centroid of the red cells noisy by about a pixel.
    assert!((ul - u).abs() < 2.0 && (vl - v).abs() < 2.0);
    assert!((vl - vr).abs() < 1.0, "rectified: the same row");
    let disparity = k.disparity(rig.baseline, z);
    assert!(
        ((ul - ur) - disparity).abs() < 1.5,
        "disparity {} vs {disparity}",
        ul - ur
    );

    // Rendered depth (metres) against ray casting, over the pixels both hit.
    let depth = frame.depth.as_ref().unwrap();
    let (rays, segmentation) = ray_depth_and_segmentation(env.data_mut(), &rig);
    let mut errors: Vec<f32> = depth
        .iter()
        .zip(&rays)
        .filter(|(_, r)| r.is_finite() && **r < 5.0)
        .map(|(d, r)| (d - r).abs())
        .collect();
    errors.sort_by(f32::total_cmp);
    let median = errors[errors.len() / 2];
    eprintln!(
        "rendered vs ray depth: median {median:.2e} m, p95 {:.2e} m",
        errors[errors.len() * 95 / 100]
    );
    assert!(median < 2e-3, "median depth disagreement {median} m");
    assert!(segmentation.iter().any(|&g| g >= 0));
}

#[test]
fn the_pick_place_expert_puts_the_block_in_the_bin() {
    let config = EnvConfig::new(TaskKind::PickPlace);
    let mut results = Vec::new();
    for seed in 0..10 {
        let mut env = Env::new(&config, seed).unwrap();
        if !env.can_render() {
            eprintln!("SKIPPED: no EGL renderer on this machine");
            return;
        }
        results.push(expert_episode(&mut env));
    }
    let successes = results.iter().filter(|(s, _)| *s).count();
    eprintln!(
        "pick-place expert: {successes}/10, steps {:?}",
        results.iter().map(|r| r.1).collect::<Vec<_>>()
    );
    assert!(successes >= 9, "the expert succeeded on {successes}/10 seeds");
}
