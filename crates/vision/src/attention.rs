//! Scaled dot-product attention, softmax(Q K^T / sqrt(d_h)) V, the one implementation every
//! attention layer of the project calls (the ViTs, the Stereo Transformer).
//!
//! Where no gradient is recorded (inference, the frozen ViTs) it is burn Flex's fused kernel,
//! which forms the scores and their softmax per head without the separate scale, max, exp and
//! sum passes of the plain tensor ops; under autodiff it is the plain ops (burn's autodiff
//! runs the fused op as its fallback, whose extra clamps keep tensors alive for backward).

use burn::prelude::*;
use burn::tensor::activation::softmax;
use burn::tensor::module::attention;
use burn::tensor::ops::AttentionModuleOptions;

/// q (B, H, Nq, dh), k (B, H, Nk, dh), v (B, H, Nk, dv) -> (B, H, Nq, dv)
pub fn scaled_dot_product(q: Tensor<4>, k: Tensor<4>, v: Tensor<4>) -> Tensor<4> {
    if q.is_autodiff() {
        let scale = (q.dims()[3] as f64).sqrt().recip();
        // (B, H, Nq, dh) x (B, H, dh, Nk) -> (B, H, Nq, Nk)
        softmax(q.matmul(k.swap_dims(2, 3)) * scale, 3).matmul(v)
    } else {
        attention(q, k, v, None, None, AttentionModuleOptions::default())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::Distribution;

    #[test]
    fn the_fused_kernel_equals_the_plain_ops_and_gradients_flow() {
        let device = Device::flex();
        let random = |shape: [usize; 4]| Tensor::<4>::random(shape, Distribution::Normal(0.0, 1.5), &device);
        // short and long sequences: Flex picks its naive kernel, or its tiled (flash) one once the
        // scores of a head pass 256K elements
        for (nq, nk) in [(5, 7), (520, 520)] {
            let (q, k, v) = (
                random([2, 3, nq, 8]),
                random([2, 3, nk, 8]),
                random([2, 3, nk, 4]),
            );
            let fused = scaled_dot_product(q.clone(), k.clone(), v.clone());
            let train = device.clone().autodiff();
            let on = |t: &Tensor<4>| Tensor::<4>::from_data(t.to_data(), &train).require_grad();
            let (qa, ka, va) = (on(&q), on(&k), on(&v));
            let plain = scaled_dot_product(qa.clone(), ka.clone(), va.clone());
            let diff = (plain.clone().inner() - fused).abs().max().into_scalar::<f32>();
            assert!(diff < 1e-5, "key length {nk}: fused and plain differ by {diff}");
            let grads = plain.sum().backward();
            for (name, t) in [("q", &qa), ("k", &ka), ("v", &va)] {
                let g = t.grad(&grads).unwrap_or_else(|| panic!("no gradient for {name}"));
                assert!(
                    g.abs().sum().into_scalar::<f32>() > 0.0,
                    "zero gradient for {name}"
                );
            }
        }
    }
}
