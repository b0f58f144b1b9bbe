//! Conv2d with its own kernels on burn Flex: forward, weight gradient and input gradient, each a
//! GEMM over im2col columns of a few images at a time (`kernels.rs`):
//!
//!   y = W (O, C*kh*kw) @ columns,   dW = dY (O, B*Ho*Wo) @ columns^T,   dX = col2im(W^T @ dY).
//!
//! Why: burn Flex runs the forward pass through a general conv3d path whose NHWC im2col is most
//! of its time at the backbone's shapes, the weight gradient as another convolution and the input
//! gradient as a transposed convolution, each about as slow as the others, so all three are
//! replaced. What it gained, shape by shape: docs/results/train-step-cpu.md.
//!
//! The operation is a burn backend extension: its autodiff implementation carries the backward
//! pass and calls the backend's gradient methods. On Flex with f32 those are these kernels; on
//! every other backend and dtype they are burn's own (the trait's default bodies).

mod kernels;

use burn::backend::autodiff::Autodiff;
use burn::backend::autodiff::NodeId;
use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::backend::ops::{ConvOptions, ModuleOps};
use burn::backend::tensor::FloatTensor;
use burn::backend::{Backend, Flex, TensorMetadata, backend_extension};
use burn::nn::PaddingConfig2d;
use burn::nn::conv::Conv2d;
use burn::prelude::*;
use burn::tensor::{DType, TensorData};

use kernels::ConvGeometry;

#[backend_extension(Flex, Autodiff, Cube: cfg(any(feature = "wgpu", feature = "cuda")))]
pub trait ConvGradKernels: Backend {
    /// conv2d without bias: x (B, C, H, W), weight (O, C, kh, kw) -> (B, O, Ho, Wo).
    fn conv2d_own_grads(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        options: ConvOptions<2>,
    ) -> FloatTensor<Self> {
        Self::conv2d(x, weight, None, options)
    }

    /// dW (O, C, kh, kw) from x and the output gradient dY (B, O, Ho, Wo).
    fn conv2d_weight_grad(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        grad: FloatTensor<Self>,
        options: ConvOptions<2>,
    ) -> FloatTensor<Self> {
        Self::conv2d_weight_backward(x, weight, grad, options)
    }

    /// dX (B, C, H, W) from the weight and the output gradient dY (B, O, Ho, Wo).
    fn conv2d_input_grad(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        grad: FloatTensor<Self>,
        options: ConvOptions<2>,
    ) -> FloatTensor<Self> {
        Self::conv2d_x_backward(x, weight, grad, options)
    }
}

/// The geometry of an f32 convolution the kernels take (dilation 1, one group), else None.
fn flex_geometry(x: &FlexTensor, weight: &FlexTensor, options: &ConvOptions<2>) -> Option<ConvGeometry> {
    if x.dtype() != DType::F32
        || weight.dtype() != DType::F32
        || options.dilation != [1, 1]
        || options.groups != 1
    {
        return None;
    }
    let [batch, c_in, h, w] = x.shape().dims();
    let [c_out, _, k_h, k_w] = weight.shape().dims();
    let [(top, bottom), (left, right)] = options.padding;
    let out = |n: usize, before: usize, after: usize, k: usize, s: usize| (n + before + after - k) / s + 1;
    Some(ConvGeometry {
        batch,
        c_in,
        in_hw: [h, w],
        c_out,
        kernel: [k_h, k_w],
        stride: options.stride,
        pad: [top, left],
        out_hw: [
            out(h, top, bottom, k_h, options.stride[0]),
            out(w, left, right, k_w, options.stride[1]),
        ],
    })
}

/// Runs `f` on the f32 values of a Flex tensor in row-major order: borrowed when the tensor is
/// contiguous (the graph keeps its inputs alive, so taking them would copy), copied otherwise.
fn with_values<R>(t: &FlexTensor, f: impl FnOnce(&[f32]) -> R) -> R {
    match t.as_slice::<f32>() {
        Some(values) => f(values),
        None => f(t
            .to_contiguous()
            .as_slice::<f32>()
            .unwrap_or_else(|| unreachable!("a contiguous f32 tensor"))),
    }
}

fn flex_tensor(values: Vec<f32>, shape: [usize; 4]) -> FlexTensor {
    FlexTensor::from_data(TensorData::new(values, shape))
}

/// GPU backends keep burn's convolution and its gradients (the default bodies).
#[cfg(any(feature = "wgpu", feature = "cuda"))]
impl ConvGradKernels for burn::backend::Cube {}

impl ConvGradKernels for Flex {
    fn conv2d_own_grads(x: FlexTensor, weight: FlexTensor, options: ConvOptions<2>) -> FlexTensor {
        flex_geometry(&x, &weight, &options)
            .map(|g| {
                let y = with_values(&x, |x| with_values(&weight, |w| kernels::forward(x, w, &g)));
                flex_tensor(y, [g.batch, g.c_out, g.out_hw[0], g.out_hw[1]])
            })
            .unwrap_or_else(|| Self::conv2d(x, weight, None, options))
    }

    fn conv2d_weight_grad(
        x: FlexTensor,
        weight: FlexTensor,
        grad: FlexTensor,
        options: ConvOptions<2>,
    ) -> FlexTensor {
        flex_geometry(&x, &weight, &options)
            .map(|g| {
                let dw = with_values(&x, |x| with_values(&grad, |dy| kernels::weight_grad(x, dy, &g)));
                flex_tensor(dw, [g.c_out, g.c_in, g.kernel[0], g.kernel[1]])
            })
            .unwrap_or_else(|| Self::conv2d_weight_backward(x, weight, grad, options))
    }

    fn conv2d_input_grad(
        x: FlexTensor,
        weight: FlexTensor,
        grad: FlexTensor,
        options: ConvOptions<2>,
    ) -> FlexTensor {
        flex_geometry(&x, &weight, &options)
            .map(|g| {
                let dx = with_values(&weight, |w| {
                    with_values(&grad, |dy| kernels::input_grad(w, dy, &g))
                });
                flex_tensor(dx, [g.batch, g.c_in, g.in_hw[0], g.in_hw[1]])
            })
            .unwrap_or_else(|| Self::conv2d_x_backward(x, weight, grad, options))
    }
}

impl<B: Backend + ConvGradKernels, C: CheckpointStrategy> ConvGradKernels for Autodiff<B, C> {
    fn conv2d_own_grads(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        options: ConvOptions<2>,
    ) -> FloatTensor<Self> {
        #[derive(Debug)]
        struct ConvBackward;

        impl<B: Backend + ConvGradKernels> Backward<B, 2> for ConvBackward {
            type State = (NodeId, NodeId, ConvOptions<2>);

            fn backward(
                self,
                ops: Ops<Self::State, 2>,
                grads: &mut Gradients,
                checkpointer: &mut Checkpointer,
            ) {
                let [node_x, node_weight] = ops.parents;
                let grad = grads.consume::<B>(&ops.node);
                let (x_state, weight_state, options) = ops.state;
                let x = checkpointer.retrieve_node_output::<B::FloatTensorPrimitive>(x_state);
                let weight = checkpointer.retrieve_node_output::<B::FloatTensorPrimitive>(weight_state);
                if let Some(node) = node_x {
                    let dx = B::conv2d_input_grad(x.clone(), weight.clone(), grad.clone(), options.clone());
                    grads.register::<B>(node.id, dx);
                }
                if let Some(node) = node_weight {
                    grads.register::<B>(node.id, B::conv2d_weight_grad(x, weight, grad, options));
                }
            }
        }

        match ConvBackward
            .prepare::<C>([x.node(), weight.node()])
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(mut prep) => {
                let x_state = prep.checkpoint(&x);
                let weight_state = prep.checkpoint(&weight);
                prep.finish(
                    (x_state, weight_state, options.clone()),
                    B::conv2d_own_grads(x.into_primitive(), weight.into_primitive(), options),
                )
            }
            OpsKind::UnTracked(prep) => prep.finish(B::conv2d_own_grads(
                x.into_primitive(),
                weight.into_primitive(),
                options,
            )),
        }
    }
}

/// `conv.forward(x)` (dilation 1, one group) with the gradients above; `Same` padding runs burn's.
/// x (B, C_in, H, W) -> (B, C_out, H_out, W_out)
pub fn conv2d(conv: &Conv2d, x: Tensor<4>) -> Tensor<4> {
    let (top, left, bottom, right) = match conv.padding {
        PaddingConfig2d::Explicit(top, left, bottom, right) => (top, left, bottom, right),
        PaddingConfig2d::Valid => (0, 0, 0, 0),
        PaddingConfig2d::Same => return conv.forward(x),
    };
    let options = ConvOptions {
        stride: conv.stride,
        padding: [(top, bottom), (left, right)],
        dilation: conv.dilation,
        groups: conv.groups,
    };
    let out = conv2d_weight(x, conv.weight.val(), options);
    match &conv.bias {
        Some(bias) => {
            let c_out = bias.dims()[0];
            out + bias.val().reshape([1, c_out, 1, 1])
        }
        None => out,
    }
}

/// The convolution of x (B, C, H, W) by weight (O, C, kh, kw) without bias.
pub fn conv2d_weight(x: Tensor<4>, weight: Tensor<4>, options: ConvOptions<2>) -> Tensor<4> {
    assert!(
        options.dilation == [1, 1] && options.groups == 1,
        "conv_grad needs dilation 1 and one group"
    );
    Tensor::from_dispatch(burn::backend::Dispatch::conv2d_own_grads(
        x.into_dispatch(),
        weight.into_dispatch(),
        options,
    ))
}

/// Checks a convolution implementation against burn's `Conv2d::forward`.
#[cfg(test)]
mod check {
    use burn::nn::PaddingConfig2d;
    use burn::nn::conv::{Conv2d, Conv2dConfig};
    use burn::prelude::*;
    use burn::tensor::Distribution;

    /// (C_in, C_out, kernel, stride, padding, H, W, bias)
    pub type Case = (usize, usize, usize, usize, usize, usize, usize, bool);

    fn max_abs(t: Tensor<4>) -> f32 {
        t.abs().max().into_scalar::<f32>()
    }

    /// `ours` gives burn's output and its input, weight and bias gradients on `images` random
    /// inputs per case, under a loss that weights every output differently.
    pub fn against_burn(
        ours: impl Fn(&Conv2d, Tensor<4>) -> Tensor<4>,
        cases: &[Case],
        images: usize,
        seed: u64,
    ) {
        let device = Device::flex().autodiff();
        device.seed(seed);
        for &(c_in, c_out, k, s, p, h, w, bias) in cases {
            let conv = Conv2dConfig::new([c_in, c_out], [k, k])
                .with_stride([s, s])
                .with_padding(PaddingConfig2d::Explicit(p, p, p, p))
                .with_bias(bias)
                .init(&device);
            let x = Tensor::<4>::random([images, c_in, h, w], Distribution::Normal(0.0, 1.0), &device)
                .require_grad();
            let reference = conv.forward(x.clone());
            let ours = ours(&conv, x.clone());
            let what = format!("C {c_in}->{c_out} k {k} s {s} p {p} {h}x{w}");
            assert_eq!(ours.dims(), reference.dims(), "{what}");
            let err = max_abs(ours.clone() - reference.clone());
            assert!(err < 1e-4, "{what}: output max error {err}");
            let mix = Tensor::<4>::random(reference.dims(), Distribution::Normal(0.0, 1.0), &device);
            let grads_ref = (reference * mix.clone()).sum().backward();
            let grads_ours = (ours * mix).sum().backward();
            let dw_ref = conv.weight.val().grad(&grads_ref).unwrap();
            let scale = dw_ref.clone().abs().max().into_scalar::<f32>();
            let err = max_abs(conv.weight.val().grad(&grads_ours).unwrap() - dw_ref);
            assert!(
                err < 1e-5 * scale.max(1.0),
                "{what}: weight gradient max error {err} (scale {scale})"
            );
            let err = max_abs(x.grad(&grads_ours).unwrap() - x.grad(&grads_ref).unwrap());
            assert!(err < 1e-4, "{what}: input gradient max error {err}");
            if let Some(b) = &conv.bias {
                let err = (b.val().grad(&grads_ours).unwrap() - b.val().grad(&grads_ref).unwrap())
                    .abs()
                    .max()
                    .into_scalar::<f32>();
                assert!(err < 1e-4, "{what}: bias gradient max error {err}");
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::nn::conv::Conv2dConfig;
    use burn::tensor::Distribution;

    fn max_abs(t: Tensor<4>) -> f32 {
        t.abs().max().into_scalar::<f32>()
    }

    #[test]
    fn equals_burns_conv2d_with_its_gradients() {
        // on 3 images: the backbone's 3x3 and strided 3x3, its 1x1 downsample, the FPN's biased
        // convolutions, an odd-sized strided 7x7; one image per GEMM chunk (48x48 outputs), and
        // chunks of 2 + 1 (32x32); the ResNet stem (3 channels, 7x7/2) at the training crop and
        // odd sides, a stride of 3
        let cases = [
            (16, 16, 3, 1, 1, 15, 15, false),
            (16, 32, 3, 2, 1, 15, 15, false),
            (16, 32, 1, 2, 0, 15, 15, false),
            (32, 8, 1, 1, 0, 6, 5, true),
            (8, 8, 3, 1, 1, 4, 7, true),
            (3, 4, 7, 2, 3, 13, 11, false),
            (4, 4, 3, 1, 1, 48, 48, false),
            (2, 3, 3, 1, 1, 32, 32, true),
            (3, 16, 7, 2, 3, 58, 58, false),
            (3, 8, 7, 2, 3, 13, 10, true),
            (2, 4, 3, 2, 1, 9, 8, true),
            (1, 3, 5, 3, 2, 11, 7, false),
        ];
        check::against_burn(conv2d, &cases, 3, 5);
    }

    /// Central differences of L = sum(conv(x, W) * mix) at a few entries of W and x. L is
    /// linear in each, so the difference is exact up to f32 rounding.
    #[test]
    fn gradients_match_finite_differences() {
        let device = Device::flex().autodiff();
        device.seed(9);
        let options = ConvOptions::new([2, 2], [1, 1], [1, 1], 1);
        let x = Tensor::<4>::random([5, 3, 9, 8], Distribution::Normal(0.0, 1.0), &device).require_grad();
        let w = Tensor::<4>::random([4, 3, 3, 3], Distribution::Normal(0.0, 1.0), &device).require_grad();
        let mix = Tensor::<4>::random([5, 4, 5, 4], Distribution::Normal(0.0, 1.0), &device);
        let loss = |x: Tensor<4>, w: Tensor<4>| (conv2d_weight(x, w, options.clone()) * mix.clone()).sum();
        let grads = loss(x.clone(), w.clone()).backward();
        let (dx, dw) = (x.grad(&grads).unwrap(), w.grad(&grads).unwrap());
        let value = |x: Tensor<4>, w: Tensor<4>| loss(x.detach(), w.detach()).into_scalar::<f32>() as f64;
        let at = |t: &Tensor<4>, i: [usize; 4]| {
            t.clone()
                .slice([i[0]..i[0] + 1, i[1]..i[1] + 1, i[2]..i[2] + 1, i[3]..i[3] + 1])
                .into_scalar::<f32>() as f64
        };
        let bump = |t: &Tensor<4>, i: [usize; 4], by: f32| {
            let mut one = Tensor::<4>::zeros(t.dims(), &device);
            one = one.slice_assign(
                [i[0]..i[0] + 1, i[1]..i[1] + 1, i[2]..i[2] + 1, i[3]..i[3] + 1],
                Tensor::full([1, 1, 1, 1], by, &device),
            );
            t.clone() + one
        };
        let eps = 0.25;
        for i in [[0, 0, 0, 0], [3, 2, 1, 2], [1, 1, 2, 0]] {
            let fd = (value(x.clone(), bump(&w, i, eps)) - value(x.clone(), bump(&w, i, -eps)))
                / (2.0 * eps as f64);
            assert!(
                (fd - at(&dw, i)).abs() < 1e-3 + 1e-4 * fd.abs(),
                "dW{i:?}: finite difference {fd} vs {}",
                at(&dw, i)
            );
        }
        // the first row and column (padding), an interior pixel, the last ones
        for i in [[0, 0, 0, 0], [2, 1, 4, 3], [4, 2, 8, 7]] {
            let fd = (value(bump(&x, i, eps), w.clone()) - value(bump(&x, i, -eps), w.clone()))
                / (2.0 * eps as f64);
            assert!(
                (fd - at(&dx, i)).abs() < 1e-3 + 1e-4 * fd.abs(),
                "dX{i:?}: finite difference {fd} vs {}",
                at(&dx, i)
            );
        }
    }

    #[test]
    fn runs_without_autodiff() {
        let device = Device::flex();
        let conv = Conv2dConfig::new([4, 6], [3, 3])
            .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
            .init(&device);
        let x = Tensor::<4>::random([2, 4, 5, 5], Distribution::Normal(0.0, 1.0), &device);
        let err = max_abs(conv2d(&conv, x.clone()) - conv.forward(x));
        assert!(err < 1e-5, "max error {err}");
    }
}
