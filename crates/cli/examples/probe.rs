//! Diagnostic: can an encoder read where the task's objects are from the first frame? Trains
//! the cpu-small encoder + a linear head to regress, for the task's object and (when it has one)
//! its goal, the position in the left camera's frame (depth z, and x/z, y/z) by MSE, then prints
//! held-out errors per component, the median 3-D error in millimetres, and for `reach` the
//! fraction of depth errors inside the target radius (what success needs).
//!
//!     cargo run --release -p stereopolicy --example probe -- TASK VARIANT [steps] [baseline] [p2|p3] [train seeds]
//!
//! TASK: reach, pick-place, insert, hang; VARIANT: stereo, stereo-kp (C5 keypoints beside the
//! readout), rgb.
#![allow(clippy::unwrap_used)]

use burn::module::Module;
use burn::nn::{Linear, LinearConfig};
use burn::optim::{AdamWConfig, GradientsParams};
use burn::prelude::*;
use rand::{RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sp_policy::ViewFrames;
use sp_policy::encoder::{
    Crop, EncoderConfig, EncoderVariant, ImageConfig, ObsEncoder, ObsEncoderModule, TokenLevel,
};
use sp_policy::observation::push_chw;
use sp_sim::tasks::body_position;
use sp_sim::vec3::{cross, dot, norm, sub};
use sp_sim::{Env, EnvConfig, RigConfig, TaskKind};

#[derive(Module, Debug)]
struct Probe {
    encoder: ObsEncoderModule,
    head: Linear,
}

impl Probe {
    fn forward(&self, views: &[ViewFrames], mut crop: Crop<'_>) -> Tensor<2> {
        let z = self.encoder.encode(views, &mut crop);
        let [b, _, f] = z.dims();
        self.head.forward(z.reshape([b, f]))
    }
}

/// The bodies whose positions the probe regresses: the object, then the goal.
fn bodies(task: TaskKind) -> &'static [&'static str] {
    match task {
        TaskKind::Reach => &["target"],
        TaskKind::PickPlace | TaskKind::PickPlaceDepth => &["block", "bin"],
        TaskKind::Insert => &["tile", "slot"],
        TaskKind::Hang | TaskKind::HangDepth => &["ring", "peg"],
    }
}

/// (left, right) CHW floats, and per seed's first frame [z_norm, x/z, y/z] of each body.
fn frames(config: &EnvConfig, seeds: std::ops::Range<u64>) -> (Vec<f32>, Vec<f32>, Vec<Vec<f32>>, usize) {
    let (mut l, mut r, mut y) = (Vec::new(), Vec::new(), Vec::new());
    let mut env: Option<Env> = None;
    let mut size = 0;
    for seed in seeds {
        let mut e = Env::next(env.take(), config, seed).unwrap();
        let obs = e.observe().unwrap();
        let f = &obs.frames[0];
        size = f.left.height;
        push_chw(&f.left.rgb, [f.left.height, f.left.width], &mut l);
        push_chw(&f.right.rgb, [f.left.height, f.left.width], &mut r);
        let cam = e.rig().left;
        let mut row = Vec::new();
        for name in bodies(config.task) {
            let p = body_position(e.data_mut(), name);
            let d = sub(p, cam.position);
            let forward = cross(cam.y_axis, cam.x_axis);
            let z = dot(d, forward);
            row.extend([
                ((z - config.rig.distance_m) / 0.2) as f32,
                (dot(d, cam.x_axis) / z) as f32 * 2.0,
                (dot(d, cam.y_axis) / z) as f32 * 2.0,
            ]);
        }
        y.push(row);
        env = Some(e);
    }
    (l, r, y, size)
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let task = match args.get(1).map(String::as_str) {
        Some("pick-place") => TaskKind::PickPlace,
        Some("pick-place-depth") => TaskKind::PickPlaceDepth,
        Some("insert") => TaskKind::Insert,
        Some("hang") => TaskKind::Hang,
        Some("hang-depth") => TaskKind::HangDepth,
        _ => TaskKind::Reach,
    };
    let variant_name = args.get(2).map_or("stereo", String::as_str);
    let variant = if variant_name == "rgb" {
        EncoderVariant::Rgb
    } else {
        EncoderVariant::Stereo
    };
    let steps: usize = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(300);
    let baseline: f64 = args
        .get(4)
        .and_then(|s| s.parse().ok())
        .unwrap_or(RigConfig::default().baseline_m);
    let p2 = args.get(5).map(String::as_str) == Some("p2");
    // Distinct training scenes (the demo records one per demonstration).
    let train_seeds: u64 = args.get(6).and_then(|s| s.parse().ok()).unwrap_or(512);
    let config = EnvConfig {
        rig: RigConfig {
            baseline_m: baseline,
            ..RigConfig::default()
        },
        ..EnvConfig::new(task)
    };
    let outputs = 3 * bodies(task).len();
    let (tl, tr, ty, size) = frames(&config, 0..train_seeds);
    let (el, er, ey, _) = frames(&config, 1_000_000..1_000_128);
    let device = Device::flex().autodiff();
    device.seed(0);
    let mut enc = EncoderConfig::cpu_small(variant, ImageConfig::new(1, [size, size]));
    if let EncoderConfig::Stereo(c) = &mut enc {
        if p2 {
            c.token_level = TokenLevel::P2;
        }
        if variant_name == "stereo-kp" {
            c.keypoints = 32;
        }
    }
    let mut probe = Probe {
        encoder: ObsEncoderModule::new(&enc, &device).unwrap().unwrap(),
        head: LinearConfig::new(enc.feature_dim(), outputs).init(&device),
    };
    let mut opt = AdamWConfig::new()
        .with_epsilon(1e-8)
        .with_weight_decay(1e-6)
        .init();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let px = 3 * size * size;
    let batch = |idx: &[usize], l: &[f32], r: &[f32], y: &[Vec<f32>], device: &Device| {
        let n = idx.len();
        let pick = |v: &[f32]| {
            idx.iter()
                .flat_map(|&i| v[i * px..(i + 1) * px].iter().copied())
                .collect::<Vec<f32>>()
        };
        let image = |v: Vec<f32>| Tensor::<5>::from_data(TensorData::new(v, [n, 1, 3, size, size]), device);
        let views = vec![ViewFrames {
            left: image(pick(l)),
            right: Some(image(pick(r))),
            depth: None,
        }];
        let t: Vec<f32> = idx.iter().flat_map(|&i| y[i].iter().copied()).collect();
        (
            views,
            Tensor::<2>::from_data(TensorData::new(t, [n, outputs]), device),
        )
    };
    let started = std::time::Instant::now();
    for step in 0..steps {
        let idx: Vec<usize> = (0..32)
            .map(|_| (rng.next_u32() as u64 % train_seeds) as usize)
            .collect();
        let (views, t) = batch(&idx, &tl, &tr, &ty, &device);
        let loss = (probe.forward(&views, Crop::Random(&mut rng)) - t)
            .powi_scalar(2)
            .mean();
        if step % 50 == 0 {
            eprintln!(
                "step {step}: loss {:.4} ({:.0} s)",
                loss.clone().into_scalar::<f32>(),
                started.elapsed().as_secs_f64()
            );
        }
        let grads = GradientsParams::from_grads(loss.backward(), &probe);
        probe = opt.step(3e-4, probe, grads);
    }
    let valid = probe.valid();
    let idx: Vec<usize> = (0..128).collect();
    let (views, _) = batch(&idx, &el, &er, &ey, &Device::flex());
    let pred = valid
        .forward(&views, Crop::Center)
        .into_data()
        .try_to_vec::<f32>()
        .unwrap();
    let mut mae = vec![0.0f32; outputs];
    let mut errors_mm: Vec<Vec<f64>> = vec![Vec::new(); bodies(task).len()];
    let mut inside = 0;
    // (z_norm, x/z, y/z) -> camera-frame metres
    let metres = |v: &[f32]| {
        let z = config.rig.distance_m + 0.2 * v[0] as f64;
        [z * v[1] as f64 / 2.0, z * v[2] as f64 / 2.0, z]
    };
    for i in 0..128 {
        let p = &pred[i * outputs..(i + 1) * outputs];
        for k in 0..outputs {
            mae[k] += (p[k] - ey[i][k]).abs() / 128.0;
        }
        for (body, errors) in errors_mm.iter_mut().enumerate() {
            let (a, b) = (metres(&p[3 * body..]), metres(&ey[i][3 * body..]));
            errors.push(1000.0 * norm(sub(a, b)));
        }
        let z_true = config.rig.distance_m + 0.2 * ey[i][0] as f64;
        let z_err = 0.2 * (p[0] - ey[i][0]).abs() as f64;
        if z_err < 0.06 * z_true {
            inside += 1;
        }
    }
    // Predicting the mean depth: MAE 0.5 in normalised z.
    let per_body: Vec<String> = bodies(task)
        .iter()
        .enumerate()
        .map(|(k, name)| {
            let mut e = errors_mm[k].clone();
            e.sort_by(f64::total_cmp);
            format!(
                "{name}: MAE z {:.3} (chance 0.5), x/z {:.3}, y/z {:.3}, median 3-D error {:.0} mm",
                mae[3 * k],
                mae[3 * k + 1],
                mae[3 * k + 2],
                e[e.len() / 2]
            )
        })
        .collect();
    println!(
        "{task} {variant_name} baseline {baseline} p2 {p2}, {train_seeds} training scenes, {steps} steps, held out: {}{}",
        per_body.join("; "),
        if task == TaskKind::Reach {
            format!("; depth inside radius {inside}/128")
        } else {
            String::new()
        }
    );
}
