//! The bicubic resize of position embeddings, as PyTorch's `interpolate` computes it.

/// PyTorch's `interpolate(mode="bicubic", align_corners=False, antialias=False)` with an explicit
/// `scale_factor` (output / input), on a channels-last grid.
///
/// grid (h_in * w_in * C) -> (h_out * w_out * C). Source coordinate (dst + 0.5) / scale - 0.5,
/// Keys' cubic convolution with A = -0.75, taps clamped at the border.
pub fn resize_bicubic(
    grid: &[f32],
    [h_in, w_in]: [usize; 2],
    channels: usize,
    [h_out, w_out]: [usize; 2],
    scale: [f64; 2],
) -> Vec<f32> {
    // (first tap index, four weights) per output coordinate along one axis
    let taps = |n_out: usize, scale: f64| -> Vec<(isize, [f64; 4])> {
        (0..n_out)
            .map(|o| {
                let src = (o as f64 + 0.5) / scale - 0.5;
                let base = src.floor();
                (base as isize - 1, cubic_weights(src - base))
            })
            .collect()
    };
    let (rows, cols) = (taps(h_out, scale[0]), taps(w_out, scale[1]));
    let clamp = |i: isize, n: usize| i.clamp(0, n as isize - 1) as usize;
    let mut out = vec![0.0f32; h_out * w_out * channels];
    for (oy, (y0, wy)) in rows.iter().enumerate() {
        for (ox, (x0, wx)) in cols.iter().enumerate() {
            let dst = &mut out[(oy * w_out + ox) * channels..][..channels];
            for (ty, wy) in wy.iter().enumerate() {
                let y = clamp(y0 + ty as isize, h_in);
                for (tx, wx) in wx.iter().enumerate() {
                    let x = clamp(x0 + tx as isize, w_in);
                    let src = &grid[(y * w_in + x) * channels..][..channels];
                    let w = (wy * wx) as f32;
                    dst.iter_mut().zip(src).for_each(|(d, s)| *d += w * s);
                }
            }
        }
    }
    out
}

/// Weights of the taps at -1, 0, 1, 2 for a fractional offset t in [0, 1) (A = -0.75).
fn cubic_weights(t: f64) -> [f64; 4] {
    const A: f64 = -0.75;
    let near = |x: f64| ((A + 2.0) * x - (A + 3.0)) * x * x + 1.0;
    let far = |x: f64| ((A * x - 5.0 * A) * x + 8.0 * A) * x - 4.0 * A;
    [far(t + 1.0), near(t), near(1.0 - t), far(2.0 - t)]
}
