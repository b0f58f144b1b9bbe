//! Client images to the policy's input size: side-by-side frames split, CHW transposed to HWC,
//! bilinear resizing.

/// u8 RGB (H, W, 3) resized to `[out_h, out_w]` by bilinear interpolation with half-pixel
/// centres (OpenCV's INTER_LINEAR, PIL's bilinear without antialiasing).
pub fn resize_rgb(src: &[u8], [h, w]: [usize; 2], [out_h, out_w]: [usize; 2]) -> Vec<u8> {
    if [h, w] == [out_h, out_w] {
        return src.to_vec();
    }
    // For each output coordinate: the two source indices and the weight of the second.
    let taps = |out: usize, size: usize| -> Vec<(usize, usize, f32)> {
        let scale = size as f32 / out as f32;
        (0..out)
            .map(|i| {
                let x = ((i as f32 + 0.5) * scale - 0.5).clamp(0.0, (size - 1) as f32);
                let x0 = x.floor() as usize;
                (x0, (x0 + 1).min(size - 1), x - x0 as f32)
            })
            .collect()
    };
    let (rows, cols) = (taps(out_h, h), taps(out_w, w));
    let mut out = Vec::with_capacity(out_h * out_w * 3);
    for &(y0, y1, fy) in &rows {
        for &(x0, x1, fx) in &cols {
            for c in 0..3 {
                let p = |y: usize, x: usize| f32::from(src[(y * w + x) * 3 + c]);
                let top = p(y0, x0) * (1.0 - fx) + p(y0, x1) * fx;
                let bottom = p(y1, x0) * (1.0 - fx) + p(y1, x1) * fx;
                out.push((top * (1.0 - fy) + bottom * fy).round().clamp(0.0, 255.0) as u8);
            }
        }
    }
    out
}

/// A side-by-side stereo frame (H, 2W, 3) split into its left and right halves (H, W, 3).
pub fn split_side_by_side(src: &[u8], [h, w2]: [usize; 2]) -> (Vec<u8>, Vec<u8>) {
    let w = w2 / 2;
    let mut left = Vec::with_capacity(h * w * 3);
    let mut right = Vec::with_capacity(h * w * 3);
    for row in src.chunks_exact(w2 * 3).take(h) {
        left.extend_from_slice(&row[..w * 3]);
        right.extend_from_slice(&row[w * 3..2 * w * 3]);
    }
    (left, right)
}

/// Planar (3, H, W) to interleaved (H, W, 3).
pub fn chw_to_hwc(src: &[u8], [h, w]: [usize; 2]) -> Vec<u8> {
    let mut out = Vec::with_capacity(h * w * 3);
    for i in 0..h * w {
        for c in 0..3 {
            out.push(src[c * h * w + i]);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn resize_keeps_a_constant_image_and_averages_a_checker() {
        let flat = vec![90u8; 4 * 6 * 3];
        assert_eq!(resize_rgb(&flat, [4, 6], [2, 3]), vec![90u8; 2 * 3 * 3]);
        // 2x2 checker of 0 and 200 halved to one pixel: the mean.
        let checker = [0, 0, 0, 200, 200, 200, 200, 200, 200, 0, 0, 0];
        assert_eq!(resize_rgb(&checker, [2, 2], [1, 1]), vec![100, 100, 100]);
    }

    #[test]
    fn split_and_transpose_put_pixels_where_they_belong() {
        // one row, 2x2 wide: left pixel 1, right pixel 2
        let (l, r) = split_side_by_side(&[1, 1, 1, 2, 2, 2], [1, 2]);
        assert_eq!((l, r), (vec![1, 1, 1], vec![2, 2, 2]));
        assert_eq!(chw_to_hwc(&[1, 2, 3, 4, 5, 6], [1, 2]), vec![1, 3, 5, 2, 4, 6]);
    }
}
