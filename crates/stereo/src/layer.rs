//! One Stereo Transformer layer: self-attention within each image, cross-attention between the
//! images of a pair (both directions in parallel, shared weights), MLP; all pre-LayerNorm.

use burn::nn::{Gelu, LayerNorm, LayerNormConfig, Linear, LinearConfig};
use burn::prelude::*;

use crate::Attention;
use crate::attention::RopeInputs;

/// Linear(d, r d) - GELU - Linear(r d, d).
#[derive(Module, Debug)]
pub struct Mlp {
    pub fc1: Linear,
    pub act: Gelu,
    pub fc2: Linear,
}

impl Mlp {
    pub fn new(dim: usize, hidden: usize, out: usize, device: &Device) -> Self {
        Self {
            fc1: LinearConfig::new(dim, hidden).init(device),
            act: Gelu::new(),
            fc2: LinearConfig::new(hidden, out).init(device),
        }
    }

    /// (B, N, d) -> (B, N, out)
    pub fn forward<const D: usize>(&self, x: Tensor<D>) -> Tensor<D> {
        self.fc2.forward(self.act.forward(self.fc1.forward(x)))
    }
}

/// Where RoPE applies in a layer: positions of the left and right streams.
#[derive(Debug, Clone, Copy)]
pub struct LayerRope<'a> {
    pub rope: &'a crate::Rope2d,
    pub left_positions: &'a [[usize; 2]],
    pub right_positions: &'a [[usize; 2]],
    /// Also rotate queries and keys of the self-attention (the paper rotates only cross-attention).
    pub in_self_attention: bool,
}

#[derive(Module, Debug)]
pub struct StereoLayer {
    pub norm_self: LayerNorm,
    pub self_attn: Attention,
    pub norm_cross: LayerNorm,
    /// Layer norm of the other view (keys and values of the cross-attention).
    pub norm_other: LayerNorm,
    pub cross_attn: Attention,
    pub norm_mlp: LayerNorm,
    pub mlp: Mlp,
}

impl StereoLayer {
    pub fn new(dim: usize, heads: usize, mlp_ratio: usize, device: &Device) -> Self {
        let norm = || LayerNormConfig::new(dim).init(device);
        Self {
            norm_self: norm(),
            self_attn: Attention::new(dim, heads, device),
            norm_cross: norm(),
            norm_other: norm(),
            cross_attn: Attention::new(dim, heads, device),
            norm_mlp: norm(),
            mlp: Mlp::new(dim, dim * mlp_ratio, dim, device),
        }
    }

    /// left (B, Nl, d), right (B, Nr, d) -> same shapes.
    pub fn forward(&self, left: Tensor<3>, right: Tensor<3>, rope: LayerRope<'_>) -> (Tensor<3>, Tensor<3>) {
        let self_rope = |positions| {
            rope.in_self_attention.then_some(RopeInputs {
                rope: rope.rope,
                query_positions: positions,
                key_positions: positions,
            })
        };
        let attend_self = |x: Tensor<3>, positions| {
            let h = self.norm_self.forward(x.clone());
            x + self.self_attn.forward(h.clone(), h, self_rope(positions))
        };
        let left = attend_self(left, rope.left_positions);
        let right = attend_self(right, rope.right_positions);

        // Both directions read the streams as they were before this block.
        let attend_other = |x: Tensor<3>, other: Tensor<3>, own, theirs| {
            let q = self.norm_cross.forward(x.clone());
            let kv = self.norm_other.forward(other);
            let r = RopeInputs {
                rope: rope.rope,
                query_positions: own,
                key_positions: theirs,
            };
            x + self.cross_attn.forward(q, kv, Some(r))
        };
        let new_left = attend_other(
            left.clone(),
            right.clone(),
            rope.left_positions,
            rope.right_positions,
        );
        let new_right = attend_other(right, left, rope.right_positions, rope.left_positions);

        let feed = |x: Tensor<3>| x.clone() + self.mlp.forward(self.norm_mlp.forward(x));
        (feed(new_left), feed(new_right))
    }
}
