//! RGB images and their PNG encoding.

/// An RGB image, (H, W, 3) u8 row-major, row 0 at the top.
#[derive(Debug, Clone, PartialEq)]
pub struct Image {
    pub width: usize,
    pub height: usize,
    pub rgb: Vec<u8>,
}

impl Image {
    /// Mean absolute difference per channel value (0..255) from `other`, an image of the same
    /// size: how far a lossy round trip moved the pixels.
    pub fn mean_abs_difference(&self, other: &Image) -> f64 {
        let sum: u64 = self
            .rgb
            .iter()
            .zip(&other.rgb)
            .map(|(&a, &b)| u64::from(a.abs_diff(b)))
            .sum();
        sum as f64 / self.rgb.len().max(1) as f64
    }

    /// Writes the image as a PNG file, atomically.
    pub fn write_png(&self, path: &std::path::Path) -> Result<(), sp_io::WriteError> {
        sp_io::write_bytes_atomically(path, &self.encode_png())
    }

    /// PNG bytes.
    pub fn encode_png(&self) -> Vec<u8> {
        encode_png(
            [self.width, self.height],
            png::ColorType::Rgb,
            png::BitDepth::Eight,
            &self.rgb,
        )
    }

    /// Decodes 8-bit RGB or RGBA PNG bytes (alpha dropped).
    pub fn decode_png(bytes: &[u8]) -> Result<Self, String> {
        let mut decoder = png::Decoder::new(std::io::Cursor::new(bytes));
        decoder.set_transformations(png::Transformations::EXPAND | png::Transformations::STRIP_16);
        let mut reader = decoder.read_info().map_err(|e| e.to_string())?;
        let mut buf = vec![0; reader.output_buffer_size().ok_or("PNG too large")?];
        let info = reader.next_frame(&mut buf).map_err(|e| e.to_string())?;
        let (w, h) = (info.width as usize, info.height as usize);
        let channels = match info.color_type {
            png::ColorType::Rgb => 3,
            png::ColorType::Rgba => 4,
            png::ColorType::Grayscale => 1,
            png::ColorType::GrayscaleAlpha => 2,
            other => return Err(format!("unsupported PNG colour type {other:?}")),
        };
        let pixels = &buf[..w * h * channels];
        let rgb = match channels {
            3 => pixels.to_vec(),
            4 => pixels.chunks_exact(4).flat_map(|p| [p[0], p[1], p[2]]).collect(),
            1 => pixels.iter().flat_map(|&g| [g, g, g]).collect(),
            _ => pixels.chunks_exact(2).flat_map(|p| [p[0], p[0], p[0]]).collect(),
        };
        Ok(Self {
            width: w,
            height: h,
            rgb,
        })
    }
}

/// PNG bytes of `data` (samples row-major, 16-bit ones big-endian), fast compression.
pub(crate) fn encode_png(
    [width, height]: [usize; 2],
    color: png::ColorType,
    depth: png::BitDepth,
    data: &[u8],
) -> Vec<u8> {
    let mut bytes = Vec::new();
    {
        let mut encoder = png::Encoder::new(&mut bytes, width as u32, height as u32);
        encoder.set_color(color);
        encoder.set_depth(depth);
        encoder.set_compression(png::Compression::Fast);
        let mut writer = encoder
            .write_header()
            .unwrap_or_else(|e| unreachable!("in-memory PNG header: {e}"));
        writer
            .write_image_data(data)
            .unwrap_or_else(|e| unreachable!("in-memory PNG data of the right length: {e}"));
    }
    bytes
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn png_round_trip() {
        let image = Image {
            width: 3,
            height: 2,
            rgb: (0..18).map(|i| (i * 13) as u8).collect(),
        };
        assert_eq!(Image::decode_png(&image.encode_png()).unwrap(), image);
    }
}
