//! Diagnostic: can an encoder read the `reach` target's position from the first frame? Trains
//! the cpu-small encoder + a linear head to regress the target in the left camera's frame
//! (depth z, and x/z, y/z) by MSE, then prints held-out errors per component and the fraction
//! of depth errors inside the target radius (what success needs).
//!
//!     cargo run --release -p stereopolicy --example probe_reach -- stereo 300 [baseline] [p2|p3] [train seeds]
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

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}
fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// (left, right) CHW floats and [z_norm, x/z, y/z] of each seed's first frame.
fn frames(config: &EnvConfig, seeds: std::ops::Range<u64>) -> (Vec<f32>, Vec<f32>, Vec<[f32; 3]>, usize) {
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
        let target = body_position(e.data_mut(), "target");
        let d = [
            target[0] - cam.position[0],
            target[1] - cam.position[1],
            target[2] - cam.position[2],
        ];
        let forward = cross(cam.y_axis, cam.x_axis);
        let z = dot(d, forward);
        y.push([
            ((z - config.rig.distance_m) / 0.2) as f32,
            (dot(d, cam.x_axis) / z) as f32 * 2.0,
            (dot(d, cam.y_axis) / z) as f32 * 2.0,
        ]);
        env = Some(e);
    }
    (l, r, y, size)
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let variant = if args.get(1).map(String::as_str) == Some("rgb") {
        EncoderVariant::Rgb
    } else {
        EncoderVariant::Stereo
    };
    let steps: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(300);
    let baseline: f64 = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(0.06);
    let p2 = args.get(4).map(String::as_str) == Some("p2");
    // Distinct training scenes (the demo records one per demonstration).
    let train_seeds: u64 = args.get(5).and_then(|s| s.parse().ok()).unwrap_or(512);
    let config = EnvConfig {
        rig: RigConfig {
            baseline_m: baseline,
            ..RigConfig::default()
        },
        ..EnvConfig::new(TaskKind::Reach)
    };
    let (tl, tr, ty, size) = frames(&config, 0..train_seeds);
    let (el, er, ey, _) = frames(&config, 1_000_000..1_000_128);
    let device = Device::flex().autodiff();
    device.seed(0);
    let mut enc = EncoderConfig::cpu_small(variant, ImageConfig::new(1, [size, size]));
    if let (EncoderConfig::Stereo(c), true) = (&mut enc, p2) {
        c.token_level = TokenLevel::P2;
    }
    let mut probe = Probe {
        encoder: ObsEncoderModule::new(&enc, &device).unwrap().unwrap(),
        head: LinearConfig::new(enc.feature_dim(), 3).init(&device),
    };
    let mut opt = AdamWConfig::new()
        .with_epsilon(1e-8)
        .with_weight_decay(1e-6)
        .init();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let px = 3 * size * size;
    let batch = |idx: &[usize], l: &[f32], r: &[f32], y: &[[f32; 3]], device: &Device| {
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
        }];
        let t: Vec<f32> = idx.iter().flat_map(|&i| y[i]).collect();
        (views, Tensor::<2>::from_data(TensorData::new(t, [n, 3]), device))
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
    let mut mae = [0.0f32; 3];
    let mut inside = 0;
    for i in 0..128 {
        for k in 0..3 {
            mae[k] += (pred[i * 3 + k] - ey[i][k]).abs() / 128.0;
        }
        let z_true = config.rig.distance_m + 0.2 * ey[i][0] as f64;
        let z_err = 0.2 * (pred[i * 3] - ey[i][0]).abs() as f64;
        if z_err < 0.06 * z_true {
            inside += 1;
        }
    }
    // Predicting the mean depth: MAE 0.5 in normalised z.
    println!(
        "{variant:?} baseline {baseline} p2 {p2}, {train_seeds} training scenes, {steps} steps: held-out MAE z {:.3} (chance 0.5), x/z {:.3}, y/z {:.3}; depth inside radius {}/128",
        mae[0], mae[1], mae[2], inside
    );
}
