//! DDPM and DDIM against diffusers 0.43 (fixture: tools/golden/make_fixtures.py).
//! Tolerances: schedule values 1e-6 relative; one step's result 1e-5 absolute.
#![allow(clippy::unwrap_used)] // a failing unwrap is a failing test

use std::collections::HashMap;

use burn::prelude::*;
use sp_diffusion::{BetaSchedule, Ddim, NoiseSchedule, NoiseScheduler, PredictionType, SchedulerConfig};
use sp_testing::{Array, fixture_path, load, max_abs_diff, values};

fn fixture() -> HashMap<String, Array> {
    load(fixture_path(env!("CARGO_MANIFEST_DIR"), "schedulers.safetensors"))
}

fn assert_close_rel(found: &[f32], expected: &[f32], rel: f32, what: &str) {
    assert_eq!(found.len(), expected.len(), "{what}: length");
    for (i, (a, b)) in found.iter().zip(expected).enumerate() {
        assert!(
            (a - b).abs() <= rel * b.abs().max(1e-6),
            "{what}[{i}]: {a} vs {b}"
        );
    }
}

fn assert_step(found: Tensor<3>, expected: &Array, what: &str) {
    let err = max_abs_diff(&values(found), &expected.f32());
    assert!(err < 1e-5, "{what}: max abs error {err}");
}

#[test]
fn schedules_match() {
    let f = fixture();
    let cos = NoiseSchedule::new(BetaSchedule::SquaredcosCapV2, 100);
    assert_close_rel(&cos.betas, &f["squaredcos.betas"].f32(), 1e-6, "squaredcos betas");
    assert_close_rel(
        &cos.alphas_cumprod,
        &f["squaredcos.alphas_cumprod"].f32(),
        1e-6,
        "squaredcos alphas_cumprod",
    );
    let lin = NoiseSchedule::new(
        BetaSchedule::Linear {
            beta_start: 1e-4,
            beta_end: 0.02,
        },
        100,
    );
    assert_close_rel(&lin.betas, &f["linear.betas"].f32(), 1e-6, "linear betas");
    assert_close_rel(
        &lin.alphas_cumprod,
        &f["linear.alphas_cumprod"].f32(),
        1e-6,
        "linear alphas_cumprod",
    );
}

#[test]
fn add_noise_matches() {
    let f = fixture();
    let device = Device::flex();
    let s = SchedulerConfig::ddpm().build().unwrap();
    let t = f["add_noise.timesteps"].usize();
    let out = s.add_noise(f["x0"].tensor(&device), f["noise"].tensor(&device), &t);
    assert_step(out, &f["add_noise.result"], "add_noise");
}

fn with_prediction(mut config: SchedulerConfig, prediction: &str) -> SchedulerConfig {
    config.prediction_type = match prediction {
        "epsilon" => PredictionType::Epsilon,
        _ => PredictionType::Sample,
    };
    config
}

/// Checks the timesteps and every fixture step `{kind}.{prediction}.{steps}.t{t}.prev` of one
/// scheduler; steps with a `.noise` fixture get that noise, the others draw from an RNG (eta 0
/// draws none). Returns how many steps were checked.
fn check_steps(f: &HashMap<String, Array>, kind: &str, config: SchedulerConfig, prediction: &str) -> usize {
    let device = Device::flex();
    let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(0);
    let steps = config.inference_steps;
    let scheduler = with_prediction(config, prediction).build().unwrap();
    let prefix = format!("{kind}.{prediction}.{steps}");
    let expected_t = f[&format!("{prefix}.timesteps")].usize();
    assert_eq!(scheduler.timesteps(), expected_t.as_slice(), "{prefix} timesteps");
    let mut checked = 0;
    for (name, expected) in f
        .iter()
        .filter(|(k, _)| k.starts_with(&format!("{prefix}.t")) && k.ends_with(".prev"))
    {
        let t: usize = name[prefix.len() + 2..name.len() - 5]
            .parse()
            .expect("timestep in key");
        let (output, sample) = (f["model_output"].tensor(&device), f["sample"].tensor(&device));
        let out = match f.get(&name.replace(".prev", ".noise")) {
            Some(noise) => scheduler.step_with_noise(output, t, sample, noise.tensor(&device)),
            None => scheduler.step(output, t, sample, &mut rng),
        };
        assert_step(out, expected, name);
        checked += 1;
    }
    checked
}

#[test]
fn ddpm_steps_match() {
    let f = fixture();
    let mut checked = 0;
    for prediction in ["epsilon", "sample"] {
        for steps in [100, 10] {
            let config = SchedulerConfig {
                inference_steps: steps,
                ..SchedulerConfig::ddpm()
            };
            checked += check_steps(&f, "ddpm", config, prediction);
        }
    }
    assert_eq!(checked, 12);
}

#[test]
fn ddim_steps_match() {
    let f = fixture();
    let device = Device::flex();
    let mut checked = 0;
    for prediction in ["epsilon", "sample"] {
        for steps in [8, 16] {
            checked += check_steps(&f, "ddim", SchedulerConfig::ddim(steps), prediction);
        }
    }
    assert_eq!(checked, 12);
    let mut config = SchedulerConfig::ddim(8);
    config.eta = 0.5;
    let out = Ddim::new(&config).step_with_noise(
        f["model_output"].tensor(&device),
        48,
        f["sample"].tensor(&device),
        f["ddim.eta0.5.t48.noise"].tensor(&device),
    );
    assert_step(out, &f["ddim.eta0.5.t48.prev"], "ddim eta 0.5");
}
