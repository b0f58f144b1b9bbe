//! One Stereo Transformer layer: self-attention within each image, cross-attention between the
//! images of a pair (both directions in parallel, shared weights), MLP; all pre-LayerNorm.

use burn::nn::{Gelu, LayerNorm, LayerNormConfig, Linear, LinearConfig};
use burn::prelude::*;

use crate::attention::RopeInputs;
use crate::{Attention, RopeTables};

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

/// Where RoPE applies in a layer: the rotations of the left and right streams' tokens.
#[derive(Debug, Clone, Copy)]
pub struct LayerRope<'a> {
    pub left: &'a RopeTables,
    pub right: &'a RopeTables,
    /// Also rotate queries and keys of the self-attention (the paper rotates only cross-attention).
    pub in_self_attention: bool,
    /// Rotate the cross-attention's queries and keys (the paper; off in the no-RoPE ablation).
    pub in_cross_attention: bool,
}

#[derive(Module, Debug)]
pub struct StereoLayer {
    pub norm_self: LayerNorm,
    pub self_attn: Attention,
    /// The cross-attention's three parts: all None in the no-cross-attention ablation.
    pub norm_cross: Option<LayerNorm>,
    /// Layer norm of the other view (keys and values of the cross-attention).
    pub norm_other: Option<LayerNorm>,
    pub cross_attn: Option<Attention>,
    pub norm_mlp: LayerNorm,
    pub mlp: Mlp,
}

impl StereoLayer {
    /// `cross`: with the cross-attention (the paper's layer).
    pub fn new(dim: usize, heads: usize, mlp_ratio: usize, cross: bool, device: &Device) -> Self {
        let norm = || LayerNormConfig::new(dim).init(device);
        Self {
            norm_self: norm(),
            self_attn: Attention::new(dim, heads, device),
            norm_cross: cross.then(norm),
            norm_other: cross.then(norm),
            cross_attn: cross.then(|| Attention::new(dim, heads, device)),
            norm_mlp: norm(),
            mlp: Mlp::new(dim, dim * mlp_ratio, dim, device),
        }
    }

    /// Self-attention of the tokens of `x` in `rows` (their queries) over all of x.
    ///
    /// x (B, N, d), its rotations (N) -> (B, |rows|, d)
    fn attend_self(
        &self,
        x: Tensor<3>,
        tables: &RopeTables,
        rows: std::ops::Range<usize>,
        in_self_attention: bool,
    ) -> Tensor<3> {
        let [b, n, d] = x.dims();
        let h = self.norm_self.forward(x.clone());
        let (query, x, query_tables) = if rows == (0..n) {
            (h.clone(), x, tables.clone())
        } else {
            (
                h.clone().slice([0..b, rows.clone(), 0..d]),
                x.slice([0..b, rows.clone(), 0..d]),
                tables.slice(rows),
            )
        };
        let r = in_self_attention.then_some(RopeInputs {
            query: &query_tables,
            key: tables,
        });
        x + self.self_attn.forward(query, h, r)
    }

    /// Cross-attention of x's tokens to the other image's (rotated when `rotate`), then the MLP.
    ///
    /// x (B, Nx, d), other (B, No, d) -> (B, Nx, d)
    fn attend_other_and_feed(
        &self,
        x: Tensor<3>,
        other: Tensor<3>,
        [own, theirs]: [&RopeTables; 2],
        rotate: bool,
    ) -> Tensor<3> {
        let x = match (&self.norm_cross, &self.norm_other, &self.cross_attn) {
            (Some(norm_cross), Some(norm_other), Some(attn)) => {
                let q = norm_cross.forward(x.clone());
                let kv = norm_other.forward(other);
                let r = rotate.then_some(RopeInputs {
                    query: own,
                    key: theirs,
                });
                x + attn.forward(q, kv, r)
            }
            _ => x,
        };
        x.clone() + self.mlp.forward(self.norm_mlp.forward(x))
    }

    /// left (B, Nl, d), right (B, Nr, d) -> same shapes.
    pub fn forward(&self, left: Tensor<3>, right: Tensor<3>, rope: LayerRope<'_>) -> (Tensor<3>, Tensor<3>) {
        let (nl, nr) = (left.dims()[1], right.dims()[1]);
        let left = self.attend_self(left, rope.left, 0..nl, rope.in_self_attention);
        let right = self.attend_self(right, rope.right, 0..nr, rope.in_self_attention);
        // Both directions read the streams as they were before this block.
        let rotate = rope.in_cross_attention;
        let new_left =
            self.attend_other_and_feed(left.clone(), right.clone(), [rope.left, rope.right], rotate);
        let new_right = self.attend_other_and_feed(right, left, [rope.right, rope.left], rotate);
        (new_left, new_right)
    }

    /// What `forward` gives for the left stream's first token (the CLS readout of a last layer),
    /// without computing the rest: its self-attention and cross-attention queries only, no right
    /// stream beyond its self-attention (the cross-attention's keys), the MLP on one token.
    ///
    /// left (B, Nl, d), right (B, Nr, d) -> (B, 1, d)
    pub fn forward_first_left(&self, left: Tensor<3>, right: Tensor<3>, rope: LayerRope<'_>) -> Tensor<3> {
        let nr = right.dims()[1];
        let first = self.attend_self(left, rope.left, 0..1, rope.in_self_attention);
        let right = self.attend_self(right, rope.right, 0..nr, rope.in_self_attention);
        let first_tables = rope.left.slice(0..1);
        self.attend_other_and_feed(first, right, [&first_tables, rope.right], rope.in_cross_attention)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Rope2d;
    use burn::tensor::Distribution;

    #[test]
    fn the_first_left_token_alone_matches_the_full_layer() {
        let device = Device::flex();
        let rope = Rope2d::new(8, 100.0);
        let grid: Vec<[usize; 2]> = (0..2).flat_map(|y| (0..3).map(move |x| [y, x])).collect();
        let mut left_positions = grid.clone();
        left_positions.insert(0, [0, 0]);
        let (left_tables, right_tables) =
            (rope.tables(&left_positions, &device), rope.tables(&grid, &device));
        let left = Tensor::<3>::random([2, 7, 32], Distribution::Normal(0.0, 1.0), &device);
        let right = Tensor::<3>::random([2, 6, 32], Distribution::Normal(0.0, 1.0), &device);
        // the paper's layer, and the ablations without cross-attention and without RoPE
        for (cross, in_cross_attention) in [(true, true), (false, true), (true, false)] {
            let layer = StereoLayer::new(32, 4, 2, cross, &device);
            for in_self_attention in [false, true] {
                let rope = LayerRope {
                    left: &left_tables,
                    right: &right_tables,
                    in_self_attention,
                    in_cross_attention,
                };
                let (full, _) = layer.forward(left.clone(), right.clone(), rope);
                let first = layer.forward_first_left(left.clone(), right.clone(), rope);
                let error = (full.slice([0..2, 0..1, 0..32]) - first)
                    .abs()
                    .max()
                    .into_scalar::<f32>();
                assert!(
                    error < 1e-5,
                    "cross {cross}, RoPE in cross {in_cross_attention}, in self {in_self_attention}: {error}"
                );
            }
        }
    }
}
