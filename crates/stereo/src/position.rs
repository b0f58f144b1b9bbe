//! Fixed 2D sine-cosine position embeddings (MAE's `get_2d_sincos_pos_embed`), added to the
//! tokens of both images when a transformer is configured with `absolute_positions`.
//!
//! RoPE in cross-attention tells a token only where the other image's tokens are relative to it
//! (the disparity); the values it mixes carry no position, so a pooled readout cannot say where
//! in the image something is. Without DINOv2 (whose patch tokens carry their own position
//! embedding) the stereo encoder has no other source of it: the RGB baseline's spatial softmax,
//! by contrast, outputs image coordinates directly.

use burn::prelude::*;

/// (h*w, d) embedding of a row-major grid: the first d/2 channels encode the row, the last d/2
/// the column; each half is [sin(p w_k), cos(p w_k)] for w_k = 10000^(-k / (d/4)), k < d/4.
/// `d` must be a multiple of 4.
pub fn sincos_2d(h: usize, w: usize, d: usize, device: &Device) -> Tensor<2> {
    let quarter = d / 4;
    let omega: Vec<f64> = (0..quarter)
        .map(|k| 10000f64.powf(-(k as f64) / quarter as f64))
        .collect();
    let mut values = Vec::with_capacity(h * w * d);
    for y in 0..h {
        for x in 0..w {
            for position in [y as f64, x as f64] {
                values.extend(omega.iter().map(|o| (position * o).sin() as f32));
                values.extend(omega.iter().map(|o| (position * o).cos() as f32));
            }
        }
    }
    Tensor::from_data(TensorData::new(values, [h * w, d]), device)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_the_closed_form() {
        let device = Device::flex();
        let pe = sincos_2d(2, 3, 8, &device)
            .into_data()
            .try_to_vec::<f32>()
            .unwrap_or_default();
        // token (row 1, column 2) is index 5; omega = [1, 0.01]
        let token = &pe[5 * 8..6 * 8];
        let expected = [
            1f32.sin(),
            0.01f32.sin(),
            1f32.cos(),
            0.01f32.cos(),
            2f32.sin(),
            0.02f32.sin(),
            2f32.cos(),
            0.02f32.cos(),
        ];
        for (a, b) in token.iter().zip(expected) {
            assert!((a - b).abs() < 1e-6, "{token:?} vs {expected:?}");
        }
    }
}
