//! The benchmark tasks end to end in MuJoCo: the experts succeed (reach, pick-place, insert, hang), the cameras
//! see the reach target where the rig's geometry puts it (with the disparity of its depth), and
//! rendered depth agrees with ray casting.
#![allow(clippy::unwrap_used)] // a failing unwrap is a failing test

use sp_sim::render::ray_depth_and_segmentation;
use sp_sim::{Env, EnvConfig, TaskKind};

/// Held by every test of this file: they render one at a time. With several renderers of this
/// process rendering at once, this binary died with SIGSEGV inside Mesa in one run of about five
/// (session 9, after the creation/destruction lock in sp_sim::render); the cause is not found.
static ONE_RENDERER: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn one_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    ONE_RENDERER
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
}

fn config() -> EnvConfig {
    let mut c = EnvConfig::new(TaskKind::Reach);
    c.depth = true;
    c
}

/// Rolls the expert out; returns (success, steps), and checks that it passes the task's stages
/// in their order: each stage is first reached after the one before it, success last.
fn expert_episode(env: &mut Env) -> (bool, usize) {
    let stages = env.stages().len();
    let mut first_reached = vec![None; stages + 1];
    for step in 1..=env.max_steps() {
        let action = env.expert_action();
        let out = env.step(&action).unwrap();
        assert_eq!(out.stage == stages, out.success, "the last stage is success");
        for reached in first_reached.iter_mut().take(out.stage + 1).skip(1) {
            reached.get_or_insert(step);
        }
        if out.done {
            if out.success {
                let order: Vec<usize> = first_reached.iter().flatten().copied().collect();
                assert_eq!(
                    order.len(),
                    stages,
                    "stages {:?} reached at {order:?}",
                    env.stages()
                );
                assert!(
                    order.windows(2).all(|w| w[0] < w[1]),
                    "stages {:?} reached at {order:?}",
                    env.stages()
                );
            }
            return (out.success, step);
        }
    }
    (false, env.max_steps())
}

#[test]
fn the_reach_expert_touches_the_target() {
    let _one = one_at_a_time();
    expert_succeeds_on_95_percent_of_50_seeds(TaskKind::Reach);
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
    let _one = one_at_a_time();
    let mut env = Env::new(&config(), 3).unwrap();
    if !sp_sim::test_support::renders_or_skip(&env) {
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
    let disparity = k.disparity(rig.baseline_m, z);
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

/// The scripted expert of `task` over seeds 0..50: at least 95% must succeed (the rate is printed).
fn expert_succeeds_on_95_percent_of_50_seeds(task: TaskKind) {
    let config = EnvConfig::new(task);
    let mut results = Vec::new();
    let mut env: Option<Env> = None;
    for seed in 0..50 {
        let mut e = Env::next(env.take(), &config, seed).unwrap();
        if !sp_sim::test_support::renders_or_skip(&e) {
            return;
        }
        results.push(expert_episode(&mut e));
        env = Some(e);
    }
    let failed: Vec<usize> = (0..50).filter(|&s| !results[s].0).collect();
    let mut steps: Vec<usize> = results.iter().filter(|r| r.0).map(|r| r.1).collect();
    steps.sort_unstable();
    eprintln!(
        "{} expert: {}/50 succeed, median {} steps (limit {}); failed seeds {failed:?}",
        task.name(),
        50 - failed.len(),
        steps.get(steps.len() / 2).copied().unwrap_or(0),
        task.build().max_steps()
    );
    assert!(
        failed.len() <= 2,
        "the {} expert failed on seeds {failed:?}",
        task.name()
    );
}

#[test]
fn the_pick_place_expert_puts_the_block_in_the_bin() {
    let _one = one_at_a_time();
    expert_succeeds_on_95_percent_of_50_seeds(TaskKind::PickPlace);
}

#[test]
fn the_pick_place_depth_expert_takes_the_block_off_its_unseen_support() {
    let _one = one_at_a_time();
    expert_succeeds_on_95_percent_of_50_seeds(TaskKind::PickPlaceDepth);
}

#[test]
fn the_hang_depth_expert_hangs_the_ring_on_the_unseen_peg_support() {
    let _one = one_at_a_time();
    expert_succeeds_on_95_percent_of_50_seeds(TaskKind::HangDepth);
}

#[test]
fn the_insert_expert_puts_the_tile_into_the_slot() {
    let _one = one_at_a_time();
    expert_succeeds_on_95_percent_of_50_seeds(TaskKind::Insert);
}

#[test]
fn the_hang_expert_hangs_the_ring_on_the_peg() {
    let _one = one_at_a_time();
    expert_succeeds_on_95_percent_of_50_seeds(TaskKind::Hang);
}

/// Pearson correlation of two equally long series.
fn correlation(a: &[f64], b: &[f64]) -> f64 {
    let mean = |x: &[f64]| x.iter().sum::<f64>() / x.len() as f64;
    let (ma, mb) = (mean(a), mean(b));
    let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
    for (x, y) in a.iter().zip(b) {
        sab += (x - ma) * (y - mb);
        saa += (x - ma) * (x - ma);
        sbb += (y - mb) * (y - mb);
    }
    sab / (saa * sbb).sqrt()
}

#[test]
fn the_reach_target_looks_the_same_at_every_depth_in_the_left_image() {
    let _one = one_at_a_time();
    use rand::SeedableRng;
    use sp_sim::tasks::{Reach, Task};
    let rig = sp_sim::StereoPair::external(&config().rig);
    let k = rig.intrinsics;
    let mut reach = Reach::default();
    let (mut us, mut vs, mut sizes, mut depths, mut disparity_errors) =
        (vec![], vec![], vec![], vec![], vec![]);
    for seed in 0..2000 {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        reach.sample(&mut rng, &rig).unwrap();
        let (centre, radius) = reach.target();
        let [u, v, z] = rig.left.project(&k, centre);
        let [ur, _, _] = rig.right.project(&k, centre);
        us.push(u);
        vs.push(v);
        sizes.push(k.fx * radius / z);
        depths.push(z);
        disparity_errors.push(((u - ur) - k.disparity(rig.baseline_m, z)).abs());
    }
    let (cu, cv) = (correlation(&us, &depths), correlation(&vs, &depths));
    let (min_size, max_size) = sizes
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, b), &s| (a.min(s), b.max(s)));
    let (min_z, max_z) = depths
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, b), &s| (a.min(s), b.max(s)));
    let worst_disparity = disparity_errors.iter().cloned().fold(0.0, f64::max);
    eprintln!(
        "2000 seeds: corr(u, depth) {cu:+.3}, corr(v, depth) {cv:+.3}; apparent radius {min_size:.3}..{max_size:.3} px; \
         depth {min_z:.3}..{max_z:.3} m; disparity vs f*b/z worst {worst_disparity:.2e} px"
    );
    // With 2000 independent seeds a true correlation of 0 gives |r| < 0.07 at 3 standard errors.
    assert!(
        cu.abs() < 0.07 && cv.abs() < 0.07,
        "the image position predicts depth: {cu} {cv}"
    );
    assert!(max_size - min_size < 1e-6, "apparent size varies with depth");
    assert!(max_z - min_z > 0.3, "depths span {min_z}..{max_z}");
    assert!(worst_disparity < 1e-9, "disparity determines depth");
}

/// Hash of every state and image (both views, left and right) over `steps` expert steps.
fn episode_hash(task: TaskKind, seed: u64, steps: usize) -> Option<u64> {
    use std::hash::{Hash, Hasher};
    let mut config = EnvConfig::new(task);
    config.wrist = true;
    let mut env = Env::new(&config, seed).unwrap();
    if !sp_sim::test_support::renders_or_skip(&env) {
        return None;
    }
    let mut hasher = std::collections::hash_map::DefaultHasher::new();
    for _ in 0..steps {
        let obs = env.observe().unwrap();
        obs.state.iter().for_each(|v| v.to_bits().hash(&mut hasher));
        for frame in &obs.frames {
            frame.left.rgb.hash(&mut hasher);
            frame.right.rgb.hash(&mut hasher);
        }
        let action = env.expert_action();
        env.step(&action).unwrap();
    }
    Some(hasher.finish())
}

#[test]
fn the_same_seed_gives_the_same_states_and_images() {
    let _one = one_at_a_time();
    for task in [
        TaskKind::Reach,
        TaskKind::PickPlace,
        TaskKind::PickPlaceDepth,
        TaskKind::Insert,
        TaskKind::Hang,
        TaskKind::HangDepth,
    ] {
        let Some(first) = episode_hash(task, 7, 12) else {
            return;
        };
        assert_eq!(
            Some(first),
            episode_hash(task, 7, 12),
            "{}: seed 7 twice",
            task.name()
        );
        assert_ne!(
            Some(first),
            episode_hash(task, 8, 12),
            "{}: seeds 7 and 8",
            task.name()
        );
        eprintln!(
            "{}: seed 7 hashes to {first:016x} twice; seed 8 differs",
            task.name()
        );
    }
}

#[test]
fn the_pick_place_depth_block_looks_the_same_at_every_depth_in_the_left_image() {
    let _one = one_at_a_time();
    use rand::SeedableRng;
    use sp_sim::tasks::{PickPlaceDepth, Task};
    let rig = sp_sim::StereoPair::external(&config().rig);
    let k = rig.intrinsics;
    let mut task = PickPlaceDepth::default();
    let (mut us, mut vs, mut sizes, mut depths, mut heights) = (vec![], vec![], vec![], vec![], vec![]);
    for seed in 0..2000 {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        task.sample(&mut rng, &rig).unwrap();
        let (centre, half) = task.block();
        let [u, v, z] = rig.left.project(&k, centre);
        us.push(u);
        vs.push(v);
        sizes.push(k.fx * half / z);
        depths.push(z);
        heights.push(centre[2]);
    }
    let (cu, cv) = (correlation(&us, &depths), correlation(&vs, &depths));
    let spread = |x: &[f64]| {
        x.iter()
            .fold((f64::MAX, f64::MIN), |(a, b), &s| (a.min(s), b.max(s)))
    };
    let ((min_size, max_size), (min_z, max_z), (low, high)) =
        (spread(&sizes), spread(&depths), spread(&heights));
    eprintln!(
        "2000 seeds: corr(u, depth) {cu:+.3}, corr(v, depth) {cv:+.3}; apparent half-size {min_size:.3}..{max_size:.3} px; \
         depth {min_z:.3}..{max_z:.3} m; block centre height {low:.3}..{high:.3} m"
    );
    // With 2000 independent seeds a true correlation of 0 gives |r| < 0.07 at 3 standard errors.
    assert!(
        cu.abs() < 0.07 && cv.abs() < 0.07,
        "the image position predicts depth: {cu} {cv}"
    );
    assert!(max_size - min_size < 1e-6, "apparent size varies with depth");
    assert!(max_z - min_z > 0.1, "depths span {min_z}..{max_z}");
}

#[test]
fn the_hang_depth_peg_looks_the_same_at_every_depth_in_the_left_image() {
    let _one = one_at_a_time();
    use rand::SeedableRng;
    use sp_sim::tasks::{Hang, Task};
    let rig = sp_sim::StereoPair::external(&config().rig);
    let k = rig.intrinsics;
    let mut task = Hang::depth_ambiguous();
    let (mut us, mut vs, mut sizes, mut depths, mut bases) = (vec![], vec![], vec![], vec![], vec![]);
    for seed in 0..8000 {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        task.sample(&mut rng, &rig).unwrap();
        let (base, radius, height) = task.peg();
        let top = [base[0], base[1], base[2] + height];
        let [u, v, z] = rig.left.project(&k, top);
        us.push(u);
        vs.push(v);
        sizes.push(k.fx * radius / z);
        depths.push(z);
        bases.push(base[2]);
    }
    let (cu, cv) = (correlation(&us, &depths), correlation(&vs, &depths));
    let spread = |x: &[f64]| {
        x.iter()
            .fold((f64::MAX, f64::MIN), |(a, b), &s| (a.min(s), b.max(s)))
    };
    let ((min_size, max_size), (min_z, max_z), (low, high)) =
        (spread(&sizes), spread(&depths), spread(&bases));
    eprintln!(
        "8000 seeds: corr(u, depth) {cu:+.3}, corr(v, depth) {cv:+.3}; apparent peg radius {min_size:.3}..{max_size:.3} px; \
         depth of the top {min_z:.3}..{max_z:.3} m; base height {low:.3}..{high:.3} m"
    );
    assert!(
        cu.abs() < 0.07 && cv.abs() < 0.07,
        "the image position predicts depth: {cu} {cv}"
    );
    assert!(max_size - min_size < 1e-6, "apparent size varies with depth");
    assert!(max_z - min_z > 0.06, "depths span {min_z}..{max_z}");
}
