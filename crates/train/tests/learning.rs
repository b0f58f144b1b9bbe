//! The diffusion head learns: on synthetic reaching trajectories a small policy's denoising loss
//! falls at least 10x within a few hundred steps, and chunks sampled by the full DDPM reverse
//! process land within 0.05 (mean absolute error, normalised units) of the expert's.

use burn::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use sp_diffusion::UnetPreset;
use sp_policy::{LinearNormalizer, LowDimPolicy, LowDimPolicyConfig};
use sp_train::synthetic::{ACTION_DIM, OBS_DIM};
use sp_train::{FitConfig, SyntheticTrajectories, fit_low_dim};

#[test]
fn loss_falls_and_samples_match_the_data() {
    let device = Device::flex();
    let eps: usize = std::env::var("EPS").ok().and_then(|s| s.parse().ok()).unwrap_or(8);
    let data = SyntheticTrajectories::generate(eps, 24, 2, 16, 7);
    let obs_norm = LinearNormalizer::fit("obs", data.obs_rows(), OBS_DIM, &[]).unwrap();
    let act_norm = LinearNormalizer::fit("action", data.action_rows(), ACTION_DIM, &[]).unwrap();
    let mut config = LowDimPolicyConfig::new(OBS_DIM, ACTION_DIM, UnetPreset::CpuSmall);
    if std::env::var("SAMPLEPRED").is_ok() { config.scheduler.prediction_type = sp_diffusion::PredictionType::Sample; }
    config.down_dims = std::env::var("DIMS").map(|s| s.split(",").map(|x| x.parse().unwrap()).collect()).unwrap_or(vec![32, 64]);
    let policy = LowDimPolicy::new(config, obs_norm, act_norm.clone(), &device.clone().autodiff()).unwrap();
    let fit = FitConfig {
        steps: std::env::var("STEPS").ok().and_then(|s| s.parse().ok()).unwrap_or(400),
        batch_size: std::env::var("BATCH").ok().and_then(|s| s.parse().ok()).unwrap_or(32),
        lr: std::env::var("LR").ok().and_then(|s| s.parse().ok()).unwrap_or(2e-3),
        warmup_steps: 20,
        ..FitConfig::default()
    };
    let (raw, ema, report) = fit_low_dim(policy, &data, &fit, None).unwrap();
    let mean = |s: &[f32]| s.iter().sum::<f32>() / s.len() as f32;
    let (first, last) = (mean(&report.losses[1..11]), mean(&report.losses[report.losses.len() - 20..]));
    eprintln!("loss {first:.4} -> {last:.4} ({:.1}x), {:.0} samples/s", first / last, report.samples_per_sec);
    assert!(first / last >= 10.0, "loss fell only {:.1}x ({first} -> {last})", first / last);

    let indices: Vec<usize> = (0..data.len()).step_by(6).collect();
    let (obs, actions) = data.batch(&indices, &device);
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let raw_sampled = raw.valid().sample(obs.clone(), &mut rng).unwrap();
    let raw_err = (act_norm.normalize(raw_sampled) - act_norm.normalize(actions.clone())).abs().mean().into_scalar::<f32>();
    eprintln!("raw {raw_err}");
    let ddim = ema.model().clone().with_scheduler(sp_diffusion::SchedulerConfig::ddim(16)).unwrap();
    let ddim_sampled = ddim.sample(obs.clone(), &mut rng).unwrap();
    if std::env::var("DEBUG").is_ok() {
        let w = 4;
        eprintln!("obs {:?}", obs.clone().slice([w..w+1]).into_data().to_vec::<f32>().unwrap());
        eprintln!("true {:?}", act_norm.normalize(actions.clone()).slice([w..w+1]).into_data().to_vec::<f32>().unwrap());
        eprintln!("ddim {:?}", act_norm.normalize(ddim_sampled.clone()).slice([w..w+1]).into_data().to_vec::<f32>().unwrap());
    }
    let per = (act_norm.normalize(ddim_sampled) - act_norm.normalize(actions.clone())).abs().mean_dim(2).mean_dim(1);
    eprintln!("ddim per-window {:?}", per.into_data().to_vec::<f32>().unwrap());
    let sampled = ema.model().sample(obs, &mut rng).unwrap();
    let err = (act_norm.normalize(sampled) - act_norm.normalize(actions)).abs().mean().into_scalar::<f32>();
    eprintln!("sampled chunk mean abs error: {err:.4} (normalised units, {} windows)", indices.len());
    assert!(err < 0.05, "sampled chunks are {err} from the data");
}
