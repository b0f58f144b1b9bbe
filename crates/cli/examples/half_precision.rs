//! Half precision on burn Flex (CPU): a memory-bound GEMM of the batch-1 UNet's shape, then the
//! whole UNet at batch 1 with f16 weights and activations, against f32 (time and output error).
//!
//! `cargo run --release -p stereopolicy --example half_precision [small]` (`small`: cpu-small
//! UNet; default: `paper`, 255M parameters).
use burn::module::{Module, ModuleMapper, Param};
use burn::prelude::*;
use burn::tensor::{DType, Distribution};
use sp_diffusion::UnetArchitecture;

struct Cast(DType);
impl ModuleMapper for Cast {
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        let dtype = self.0;
        param.map(|t| t.cast(dtype))
    }
}

fn median(mut f: impl FnMut()) -> f64 {
    f();
    let mut v: Vec<f64> = (0..5)
        .map(|_| {
            let t = std::time::Instant::now();
            f();
            t.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    v.sort_by(f64::total_cmp);
    v[2]
}

fn main() -> anyhow::Result<()> {
    let device = Device::flex();
    device.seed(0);
    // 16 rows (T) against a 4096 x 4096 weight: reading the weight dominates.
    let x = Tensor::<2>::random([16, 4096], Distribution::Normal(0.0, 1.0), &device);
    let w = Tensor::<2>::random([4096, 4096], Distribution::Normal(0.0, 0.02), &device);
    for dtype in [DType::F32, DType::F16, DType::BF16] {
        let (x, w) = (x.clone().cast(dtype), w.clone().cast(dtype));
        let ms = median(|| {
            let _ = x.clone().matmul(w.clone()).into_data();
        });
        println!("16x4096 @ 4096x4096 {dtype:?}: {ms:.1} ms");
    }
    let preset = if std::env::args().nth(1).as_deref() == Some("small") {
        UnetArchitecture::cpu_small()
    } else {
        UnetArchitecture::paper()
    };
    let unet = preset.config(7, 274, 16).init(&device)?;
    let sample = Tensor::<3>::random([1, 16, 7], Distribution::Normal(0.0, 1.0), &device);
    let t = Tensor::<1>::from_floats([37.0], &device);
    let cond = Tensor::<2>::random([1, 274], Distribution::Normal(0.0, 1.0), &device);
    let exact = unet.forward(sample.clone(), t.clone(), cond.clone());
    let ms32 = median(|| {
        let _ = unet.forward(sample.clone(), t.clone(), cond.clone()).into_data();
    });
    let half = unet.clone().map(&mut Cast(DType::F16));
    let (s16, t16, c16) = (sample.cast(DType::F16), t.cast(DType::F16), cond.cast(DType::F16));
    let out = half.forward(s16.clone(), t16.clone(), c16.clone());
    println!("output dtype {:?}", out.dtype());
    let err = (out.cast(DType::F32) - exact.clone())
        .abs()
        .max()
        .into_scalar::<f32>();
    let scale = exact.abs().max().into_scalar::<f32>();
    let ms16 = median(|| {
        let _ = half.forward(s16.clone(), t16.clone(), c16.clone()).into_data();
    });
    println!(
        "{preset:?} UNet batch 1 forward: f32 {ms32:.1} ms, f16 {ms16:.1} ms; max abs error {err:.4} (output scale {scale:.2})"
    );
    Ok(())
}
