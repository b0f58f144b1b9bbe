//! 2D rotary position embedding, as CroCo's `RoPE2D` with base 100 ("RoPE100").
//!
//! The head dimension D is split in halves: the first half is rotated by the token's row, the
//! second by its column. Within a half of width D' the rotation pairs element i with i + D'/2
//! (rotate-half layout) at frequency 100^(-2i/D'). Positions are integer grid coordinates.

use burn::prelude::*;

/// RoPE100 frequencies for one head dimension.
#[derive(Debug, Clone)]
pub struct Rope2d {
    /// D'/2 frequencies, D' = head_dim / 2.
    inv_freq: Vec<f64>,
    half: usize,
}

/// The rotation of one token stream: cos and sin of every token's row and column angles,
/// (1, 1, N, D') each, built once per token grid and applied by elementwise products.
#[derive(Debug, Clone)]
pub struct RopeTables {
    cos_rows: Tensor<4>,
    sin_rows: Tensor<4>,
    cos_cols: Tensor<4>,
    sin_cols: Tensor<4>,
}

/// Row-major (row, col) of an h x w grid: N = h * w pairs.
pub fn grid_positions(h: usize, w: usize) -> Vec<[usize; 2]> {
    (0..h).flat_map(|r| (0..w).map(move |c| [r, c])).collect()
}

impl Rope2d {
    /// Frequencies for a head dimension `head_dim` (divisible by 4) and frequency base `base`.
    pub fn new(head_dim: usize, base: f64) -> Self {
        let half = head_dim / 2;
        let inv_freq = (0..half / 2)
            .map(|i| base.powf(-((2 * i) as f64) / half as f64))
            .collect();
        Self { inv_freq, half }
    }

    /// The tables of tokens at grid `positions` (N of (row, col)).
    pub fn tables(&self, positions: &[[usize; 2]], device: &Device) -> RopeTables {
        let n = positions.len();
        let table = |axis: usize, f: fn(f64) -> f64| {
            // cat(freqs, freqs): the two members of each rotated pair share a frequency
            let values: Vec<f32> = positions
                .iter()
                .flat_map(|p| {
                    (0..self.half).map(move |j| f(p[axis] as f64 * self.inv_freq[j % (self.half / 2)]) as f32)
                })
                .collect();
            Tensor::<4>::from_data(TensorData::new(values, [1, 1, n, self.half]), device)
        };
        RopeTables {
            cos_rows: table(0, f64::cos),
            sin_rows: table(0, f64::sin),
            cos_cols: table(1, f64::cos),
            sin_cols: table(1, f64::sin),
        }
    }
}

impl RopeTables {
    /// The tables of tokens `range` of the stream.
    pub fn slice(&self, range: std::ops::Range<usize>) -> Self {
        let part = |t: &Tensor<4>| {
            let [_, _, _, d] = t.dims();
            t.clone().slice([0..1, 0..1, range.clone(), 0..d])
        };
        Self {
            cos_rows: part(&self.cos_rows),
            sin_rows: part(&self.sin_rows),
            cos_cols: part(&self.cos_cols),
            sin_cols: part(&self.sin_cols),
        }
    }

    /// x (B, H, N, D') rotated by one axis: x * cos + rotate_half(x) * sin.
    fn rotate(x: Tensor<4>, cos: &Tensor<4>, sin: &Tensor<4>) -> Tensor<4> {
        let [b, h, n, d] = x.dims();
        let (x1, x2) = (
            x.clone().slice([0..b, 0..h, 0..n, 0..d / 2]),
            x.clone().slice([0..b, 0..h, 0..n, d / 2..d]),
        );
        let rotated = Tensor::cat(vec![x2.neg(), x1], 3);
        x * cos.clone() + rotated * sin.clone()
    }

    /// tokens (B, H, N, D) -> (B, H, N, D): the first half of D rotated by the row, the second
    /// by the column.
    pub fn apply(&self, tokens: Tensor<4>) -> Tensor<4> {
        let [b, h, n, d] = tokens.dims();
        let half = d / 2;
        debug_assert_eq!(self.cos_rows.dims()[2..], [n, half]);
        let y = Self::rotate(
            tokens.clone().slice([0..b, 0..h, 0..n, 0..half]),
            &self.cos_rows,
            &self.sin_rows,
        );
        let x = Self::rotate(
            tokens.slice([0..b, 0..h, 0..n, half..d]),
            &self.cos_cols,
            &self.sin_cols,
        );
        Tensor::cat(vec![y, x], 3)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dot_after_rope(rope: &Rope2d, q: &Tensor<4>, k: &Tensor<4>, pq: [usize; 2], pk: [usize; 2]) -> f32 {
        let device = q.device();
        let q = rope.tables(&[pq], &device).apply(q.clone());
        let k = rope.tables(&[pk], &device).apply(k.clone());
        (q * k).sum().into_scalar::<f32>()
    }

    #[test]
    fn depends_only_on_relative_position() {
        let device = Device::flex();
        let rope = Rope2d::new(16, 100.0);
        let q = Tensor::<4>::from_data(
            TensorData::new((0..16).map(|i| (i as f32 * 0.37).sin()).collect(), [1, 1, 1, 16]),
            &device,
        );
        let k = Tensor::<4>::from_data(
            TensorData::new((0..16).map(|i| (i as f32 * 0.91).cos()).collect(), [1, 1, 1, 16]),
            &device,
        );
        let base = dot_after_rope(&rope, &q, &k, [2, 3], [5, 1]);
        let shifted = dot_after_rope(&rope, &q, &k, [9, 10], [12, 8]);
        assert!((base - shifted).abs() < 1e-5, "{base} vs {shifted}");
        let other = dot_after_rope(&rope, &q, &k, [2, 3], [5, 2]);
        assert!(
            (base - other).abs() > 1e-2,
            "a different offset must change q.k: {base} vs {other}"
        );
        let plain = (q.clone() * k.clone()).sum().into_scalar::<f32>();
        assert!((dot_after_rope(&rope, &q, &k, [4, 4], [4, 4]) - plain).abs() < 1e-5);
    }
}
