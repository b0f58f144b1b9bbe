//! Finite-difference check of the UNet's gradients (burn autodiff) on a tiny configuration:
//! d loss / d input for every element of the condition and some of the sample, and
//! d loss / d parameter for entries of a FiLM linear, a conv, a GroupNorm and the transposed conv.
//! loss = sum(UNet(sample, t, cond) * W) for a fixed random W. Central differences in f32 with
//! h = 1e-2; tolerance |fd - ad| <= 2e-3 + 2e-2 |ad|.
#![allow(clippy::unwrap_used)] // a failing unwrap is a failing test

use burn::module::{ModuleMapper, Param, ParamId};
use burn::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use sp_diffusion::{ConditionalUnet1D, UnetArchitecture, standard_normal};

const H: f32 = 1e-2;

/// Weights seeded for reproducibility; 4 channels x 8 steps per GroupNorm group keep the
/// normalisation well conditioned for finite differences.
fn tiny(device: &Device) -> ConditionalUnet1D {
    device.seed(0);
    UnetArchitecture {
        down_dims: vec![16, 32],
        n_groups: 4,
        kernel_size: 3,
        step_embed_dim: 8,
    }
    .config(2, 3, 8)
    .init(device)
    .unwrap()
}

fn assert_close(fd: f32, ad: f32, what: &str) {
    assert!(
        (fd - ad).abs() <= 2e-3 + 2e-2 * ad.abs(),
        "{what}: finite difference {fd} vs autodiff {ad}"
    );
}

fn flat(t: Tensor<1>) -> Vec<f32> {
    t.into_data().convert::<f32>().try_to_vec::<f32>().unwrap()
}

struct Inputs {
    sample: Tensor<3>,
    t: Tensor<1>,
    cond: Tensor<2>,
    weight: Tensor<3>,
}

fn loss(model: &ConditionalUnet1D, sample: Tensor<3>, cond: Tensor<2>, x: &Inputs) -> Tensor<1> {
    (model.forward(sample, x.t.clone(), cond) * x.weight.clone()).sum()
}

/// Adds `delta` to entry `index` of the parameter `id`.
struct Nudge {
    id: ParamId,
    index: usize,
    delta: f32,
}

impl ModuleMapper for Nudge {
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        if param.id != self.id {
            return param;
        }
        let (index, delta) = (self.index, self.delta);
        param.map(|t| {
            let shape = t.shape();
            let mut values = t
                .clone()
                .into_data()
                .convert::<f32>()
                .try_to_vec::<f32>()
                .unwrap();
            values[index] += delta;
            Tensor::from_data(TensorData::new(values, shape), &t.device())
        })
    }
}

#[test]
fn input_gradients_match_finite_differences() {
    let device = Device::flex().autodiff();
    let model = tiny(&device);
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let x = Inputs {
        sample: standard_normal([2, 8, 2], &device, &mut rng),
        t: Tensor::from_floats([3.0, 71.0], &device),
        cond: standard_normal([2, 3], &device, &mut rng),
        weight: standard_normal([2, 8, 2], &device, &mut rng),
    };
    let sample = x.sample.clone().require_grad();
    let cond = x.cond.clone().require_grad();
    let grads = loss(&model, sample.clone(), cond.clone(), &x).backward();
    let d_sample = flat(sample.grad(&grads).unwrap().flatten(0, 2));
    let d_cond = flat(cond.grad(&grads).unwrap().flatten(0, 1));

    let eval = |s: Tensor<3>, c: Tensor<2>| loss(&model, s, c, &x).into_scalar::<f32>();
    let nudged3 = |t: &Tensor<3>, i: usize, d: f32| {
        let mut v = flat(t.clone().flatten(0, 2));
        v[i] += d;
        Tensor::<3>::from_data(TensorData::new(v, t.shape()), &device)
    };
    let nudged2 = |t: &Tensor<2>, i: usize, d: f32| {
        let mut v = flat(t.clone().flatten(0, 1));
        v[i] += d;
        Tensor::<2>::from_data(TensorData::new(v, t.shape()), &device)
    };
    for i in 0..6 {
        let fd = (eval(x.sample.clone(), nudged2(&x.cond, i, H))
            - eval(x.sample.clone(), nudged2(&x.cond, i, -H)))
            / (2.0 * H);
        assert_close(fd, d_cond[i], &format!("d/d cond[{i}]"));
    }
    for i in (0..16).step_by(3) {
        let fd = (eval(nudged3(&x.sample, i, H), x.cond.clone())
            - eval(nudged3(&x.sample, i, -H), x.cond.clone()))
            / (2.0 * H);
        assert_close(fd, d_sample[i], &format!("d/d sample[{i}]"));
    }
}

#[test]
fn parameter_gradients_match_finite_differences() {
    let device = Device::flex().autodiff();
    let model = tiny(&device);
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let x = Inputs {
        sample: standard_normal([2, 8, 2], &device, &mut rng),
        t: Tensor::from_floats([9.0, 40.0], &device),
        cond: standard_normal([2, 3], &device, &mut rng),
        weight: standard_normal([2, 8, 2], &device, &mut rng),
    };
    let grads = loss(&model, x.sample.clone(), x.cond.clone(), &x).backward();
    let mid = &model.mid_modules[0];
    let up = &model.up_modules[0];
    let checks: Vec<(&str, ParamId, Vec<f32>)> = vec![
        (
            "mid FiLM linear",
            mid.cond_encoder.weight.id,
            flat(mid.cond_encoder.weight.val().grad(&grads).unwrap().flatten(0, 1)),
        ),
        (
            "down conv",
            model.down_modules[0].res1.block1.conv.weight.id,
            flat(
                model.down_modules[0]
                    .res1
                    .block1
                    .conv
                    .weight
                    .val()
                    .grad(&grads)
                    .unwrap()
                    .flatten(0, 2),
            ),
        ),
        (
            "up GroupNorm gamma",
            up.res2.block2.norm.gamma.as_ref().unwrap().id,
            flat(
                up.res2
                    .block2
                    .norm
                    .gamma
                    .as_ref()
                    .unwrap()
                    .val()
                    .grad(&grads)
                    .unwrap(),
            ),
        ),
        (
            "upsample conv-transpose",
            up.upsample.weight.id,
            flat(up.upsample.weight.val().grad(&grads).unwrap().flatten(0, 2)),
        ),
        (
            "step encoder linear",
            model.diffusion_step_encoder.linear_in.weight.id,
            flat(
                model
                    .diffusion_step_encoder
                    .linear_in
                    .weight
                    .val()
                    .grad(&grads)
                    .unwrap()
                    .flatten(0, 1),
            ),
        ),
    ];
    for (name, id, ad) in checks {
        for index in [0, ad.len() / 3, ad.len() - 1] {
            let eval = |delta: f32| {
                let nudged = model.clone().map(&mut Nudge { id, index, delta });
                loss(&nudged, x.sample.clone(), x.cond.clone(), &x).into_scalar::<f32>()
            };
            let fd = (eval(H) - eval(-H)) / (2.0 * H);
            assert_close(fd, ad[index], &format!("{name}[{index}]"));
        }
    }
}
