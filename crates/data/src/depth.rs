//! Depth maps and their 16-bit PNG encoding (millimetres, 0 = no return), the format depth
//! cameras (RealSense, ZED) and LeRobot users store depth in.

/// Metres per stored unit.
pub const DEPTH_SCALE_M: f64 = 0.001;

/// A depth map, (H, W) u16 millimetres row-major, row 0 at the top; 0 where nothing was hit.
#[derive(Debug, Clone, PartialEq)]
pub struct DepthImage {
    pub width: usize,
    pub height: usize,
    pub millimetres: Vec<u16>,
}

impl DepthImage {
    /// From metres (H*W values): rounded to the millimetre, non-finite or non-positive values
    /// and values beyond 65.535 m stored as 0 (no return).
    pub fn from_metres(width: usize, height: usize, metres: &[f32]) -> Self {
        let millimetres = metres
            .iter()
            .map(|&m| {
                let mm = (f64::from(m) / DEPTH_SCALE_M).round();
                if mm.is_finite() && mm > 0.0 && mm <= f64::from(u16::MAX) {
                    mm as u16
                } else {
                    0
                }
            })
            .collect();
        Self {
            width,
            height,
            millimetres,
        }
    }

    /// Depth in metres, with None where nothing was hit.
    pub fn metres(&self) -> impl Iterator<Item = Option<f64>> + '_ {
        self.millimetres
            .iter()
            .map(|&mm| (mm > 0).then(|| f64::from(mm) * DEPTH_SCALE_M))
    }

    /// 16-bit greyscale PNG bytes.
    pub fn encode_png(&self) -> Vec<u8> {
        // PNG stores 16-bit samples big-endian.
        let data: Vec<u8> = self.millimetres.iter().flat_map(|v| v.to_be_bytes()).collect();
        crate::image::encode_png(
            [self.width, self.height],
            png::ColorType::Grayscale,
            png::BitDepth::Sixteen,
            &data,
        )
    }

    /// Decodes a 16-bit greyscale PNG; anything else is refused (an 8-bit image is not depth).
    pub fn decode_png(bytes: &[u8]) -> Result<Self, String> {
        let decoder = png::Decoder::new(std::io::Cursor::new(bytes));
        let mut reader = decoder.read_info().map_err(|e| e.to_string())?;
        let mut buf = vec![0; reader.output_buffer_size().ok_or("PNG too large")?];
        let info = reader.next_frame(&mut buf).map_err(|e| e.to_string())?;
        if info.color_type != png::ColorType::Grayscale || info.bit_depth != png::BitDepth::Sixteen {
            return Err(format!(
                "a depth PNG must be 16-bit greyscale, this one is {:?} {:?}",
                info.bit_depth, info.color_type
            ));
        }
        let (w, h) = (info.width as usize, info.height as usize);
        let millimetres = buf[..w * h * 2]
            .chunks_exact(2)
            .map(|b| u16::from_be_bytes([b[0], b[1]]))
            .collect();
        Ok(Self {
            width: w,
            height: h,
            millimetres,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn png_round_trip_keeps_every_millimetre() {
        let depth = DepthImage {
            width: 3,
            height: 2,
            millimetres: vec![0, 1, 255, 256, 4321, u16::MAX],
        };
        assert_eq!(DepthImage::decode_png(&depth.encode_png()).unwrap(), depth);
    }

    #[test]
    fn metres_are_rounded_to_the_millimetre_and_misses_stored_as_zero() {
        let d = DepthImage::from_metres(5, 1, &[0.8124, 0.0, f32::NAN, 70.0, -1.0]);
        assert_eq!(d.millimetres, vec![812, 0, 0, 0, 0]);
        assert_eq!(d.metres().next().flatten(), Some(0.812));
        assert_eq!(d.metres().nth(1).flatten(), None);
    }

    #[test]
    fn an_rgb_png_is_not_read_as_depth() {
        let rgb = crate::Image {
            width: 1,
            height: 1,
            rgb: vec![1, 2, 3],
        };
        let err = DepthImage::decode_png(&rgb.encode_png()).unwrap_err();
        assert!(err.contains("16-bit greyscale"), "{err}");
    }
}
