//! 2D rotary position embedding, as CroCo's `RoPE2D` with base 100 ("RoPE100").
//!
//! The head dimension D is split in halves: the first half is rotated by the token's row, the
//! second by its column. Within a half of width D' the rotation pairs element i with i + D'/2
//! (rotate-half layout) at frequency 100^(-2i/D'). Positions are integer grid coordinates.

use burn::prelude::*;

/// Precomputed cos/sin tables for positions 0..max_position.
#[derive(Debug, Clone)]
pub struct Rope2d {
    /// (P, D') each, P positions, D' = head_dim / 2.
    cos: Tensor<2>,
    sin: Tensor<2>,
    half: usize,
}

/// Row-major (row, col) of an h x w grid: N = h * w pairs.
pub fn grid_positions(h: usize, w: usize) -> Vec<[usize; 2]> {
    (0..h).flat_map(|r| (0..w).map(move |c| [r, c])).collect()
}

impl Rope2d {
    /// Tables for a head dimension `head_dim` (divisible by 4) and positions below `max_position`.
    pub fn new(head_dim: usize, max_position: usize, base: f64, device: &Device) -> Self {
        let half = head_dim / 2;
        let inv_freq: Vec<f64> = (0..half / 2)
            .map(|i| base.powf(-((2 * i) as f64) / half as f64))
            .collect();
        let (mut cos, mut sin) = (Vec::new(), Vec::new());
        for p in 0..max_position {
            // cat(freqs, freqs): the two members of each rotated pair share a frequency
            for j in 0..half {
                let angle = p as f64 * inv_freq[j % (half / 2)];
                cos.push(angle.cos() as f32);
                sin.push(angle.sin() as f32);
            }
        }
        Self {
            cos: Tensor::from_data(TensorData::new(cos, [max_position, half]), device),
            sin: Tensor::from_data(TensorData::new(sin, [max_position, half]), device),
            half,
        }
    }

    /// The largest position + 1 the tables cover.
    pub fn max_position(&self) -> usize {
        self.cos.dims()[0]
    }

    /// Rotates x (B, H, N, half) by 1D positions (N): x * cos + rotate_half(x) * sin.
    fn rotate_1d(&self, x: Tensor<4>, positions: &[usize]) -> Tensor<4> {
        let device = x.device();
        let [b, h, n, d] = x.dims();
        let index = Tensor::<1, Int>::from_ints(
            positions.iter().map(|&p| p as i64).collect::<Vec<_>>().as_slice(),
            &device,
        );
        // (P, D') -> (N, D') -> (1, 1, N, D')
        let cos = self.cos.clone().select(0, index.clone()).reshape([1, 1, n, d]);
        let sin = self.sin.clone().select(0, index).reshape([1, 1, n, d]);
        let (x1, x2) = (
            x.clone().slice([0..b, 0..h, 0..n, 0..d / 2]),
            x.clone().slice([0..b, 0..h, 0..n, d / 2..d]),
        );
        let rotated = Tensor::cat(vec![x2.neg(), x1], 3);
        x * cos + rotated * sin
    }

    /// tokens (B, H, N, D) with grid positions (N) of (row, col) -> (B, H, N, D)
    pub fn apply(&self, tokens: Tensor<4>, positions: &[[usize; 2]]) -> Tensor<4> {
        let [b, h, n, d] = tokens.dims();
        let half = self.half;
        debug_assert_eq!(d, 2 * half);
        let rows: Vec<usize> = positions.iter().map(|p| p[0]).collect();
        let cols: Vec<usize> = positions.iter().map(|p| p[1]).collect();
        let y = self.rotate_1d(tokens.clone().slice([0..b, 0..h, 0..n, 0..half]), &rows);
        let x = self.rotate_1d(tokens.slice([0..b, 0..h, 0..n, half..d]), &cols);
        Tensor::cat(vec![y, x], 3)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dot_after_rope(rope: &Rope2d, q: &Tensor<4>, k: &Tensor<4>, pq: [usize; 2], pk: [usize; 2]) -> f32 {
        let q = rope.apply(q.clone(), &[pq]);
        let k = rope.apply(k.clone(), &[pk]);
        (q * k).sum().into_scalar::<f32>()
    }

    #[test]
    fn depends_only_on_relative_position() {
        let device = Device::flex();
        let rope = Rope2d::new(16, 32, 100.0, &device);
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
