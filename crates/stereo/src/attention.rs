//! Multi-head attention with optional 2D RoPE on queries and keys.

use burn::nn::{Linear, LinearConfig};
use burn::prelude::*;
use sp_vision::attention::scaled_dot_product;

use crate::RopeTables;

/// The rotations of the query and the key tokens.
#[derive(Debug, Clone, Copy)]
pub struct RopeInputs<'a> {
    pub query: &'a RopeTables,
    pub key: &'a RopeTables,
}

/// softmax(Q K^T / sqrt(d_h)) V over H heads, then an output projection.
#[derive(Module, Debug)]
pub struct Attention {
    pub q: Linear,
    pub k: Linear,
    pub v: Linear,
    pub proj: Linear,
    #[module(skip)]
    heads: usize,
}

impl Attention {
    pub fn new(dim: usize, heads: usize, device: &Device) -> Self {
        let linear = || LinearConfig::new(dim, dim).init(device);
        Self {
            q: linear(),
            k: linear(),
            v: linear(),
            proj: linear(),
            heads,
        }
    }

    /// (B, N, d) -> (B, H, N, d/H)
    fn split_heads(&self, x: Tensor<3>) -> Tensor<4> {
        let [b, n, d] = x.dims();
        x.reshape([b, n, self.heads, d / self.heads]).swap_dims(1, 2)
    }

    /// query (B, Nq, d), context (B, Nk, d) -> (B, Nq, d)
    pub fn forward(&self, query: Tensor<3>, context: Tensor<3>, rope: Option<RopeInputs<'_>>) -> Tensor<3> {
        let [b, nq, d] = query.dims();
        let mut q = self.split_heads(self.q.forward(query));
        let mut k = self.split_heads(self.k.forward(context.clone()));
        let v = self.split_heads(self.v.forward(context));
        if let Some(r) = rope {
            q = r.query.apply(q);
            k = r.key.apply(k);
        }
        // (B, H, Nq, dh) -> (B, Nq, d)
        let out = scaled_dot_product(q, k, v).swap_dims(1, 2).reshape([b, nq, d]);
        self.proj.forward(out)
    }
}
