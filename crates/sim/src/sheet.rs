//! Contact sheets: RGB tiles laid out in a grid as one image.

use crate::render::Image;

/// Tiles (all the same size) in rows of `columns`, separated by a 2-pixel gap.
pub fn contact_sheet(tiles: &[Image], columns: usize) -> Image {
    let (w, h) = tiles.first().map_or((0, 0), |t| (t.width, t.height));
    let columns = columns.max(1).min(tiles.len().max(1));
    let rows = tiles.len().div_ceil(columns);
    const GAP: usize = 2;
    let (sw, sh) = (columns * (w + GAP) - GAP, rows * (h + GAP) - GAP);
    let mut rgb = vec![255u8; sw * sh * 3];
    for (i, tile) in tiles.iter().enumerate() {
        let (x0, y0) = ((i % columns) * (w + GAP), (i / columns) * (h + GAP));
        for y in 0..h {
            let src = &tile.rgb[y * w * 3..(y + 1) * w * 3];
            let dst = ((y0 + y) * sw + x0) * 3;
            rgb[dst..dst + w * 3].copy_from_slice(src);
        }
    }
    Image {
        width: sw,
        height: sh,
        rgb,
    }
}

/// A depth map (metres) as a grey image, near bright, no return (0) red, over the 2nd..98th
/// percentile of its returned values nearer than 3 m (the sky and the far ground would
/// otherwise flatten the workspace).
pub fn depth_image(depth: &[f32], width: usize, height: usize) -> Image {
    const FAR: f32 = 3.0;
    let returned = |d: f32| d > 0.0 && d < FAR;
    let mut finite: Vec<f32> = depth.iter().copied().filter(|&d| returned(d)).collect();
    finite.sort_by(f32::total_cmp);
    let at = |q: f64| {
        finite
            .get(((finite.len().max(1) - 1) as f64 * q) as usize)
            .copied()
            .unwrap_or(0.0)
    };
    let (lo, hi) = (at(0.02), at(0.98));
    let span = (hi - lo).max(1e-6);
    let rgb = depth
        .iter()
        .flat_map(|&d| {
            if d == 0.0 {
                // A sensor's "no return".
                return [200, 30, 30];
            }
            let g = if returned(d) {
                (255.0 * (1.0 - (d - lo) / span)).clamp(0.0, 255.0) as u8
            } else {
                0
            };
            [g, g, g]
        })
        .collect();
    Image { width, height, rgb }
}

/// Scales an image up by an integer factor (nearest neighbour), for legible small frames.
pub fn upscale(image: &Image, factor: usize) -> Image {
    let (w, h) = (image.width * factor, image.height * factor);
    let mut rgb = Vec::with_capacity(w * h * 3);
    for y in 0..h {
        for x in 0..w {
            let s = ((y / factor) * image.width + x / factor) * 3;
            rgb.extend_from_slice(&image.rgb[s..s + 3]);
        }
    }
    Image {
        width: w,
        height: h,
        rgb,
    }
}
