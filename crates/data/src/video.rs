//! Camera streams stored as video, as LeRobot stores them: decoding an mp4 file into RGB frames
//! with their presentation times, and encoding frames the way LeRobot's writer does (AV1 through
//! libsvtav1, yuv420p, GOP 2, CRF 30, preset 12). FFmpeg's own libraries do the work (Debian's
//! libavcodec 5.1: libdav1d decodes AV1, its native decoders H.264 and HEVC); colour conversion
//! is swscale's default BT.601 limited range in both directions, as PyAV's `to_ndarray("rgb24")`.

use std::path::{Path, PathBuf};
use std::sync::Once;

use ffmpeg::format::Pixel;
use ffmpeg::software::scaling;
use ffmpeg::util::frame::video::Video as VideoFrame;
use ffmpeg_next as ffmpeg;

use crate::{DataError, Image};

fn init() {
    static INIT: Once = Once::new();
    INIT.call_once(|| {
        // Registration is implicit in FFmpeg >= 4; init only sets up networking, which is unused.
        let _ = ffmpeg::init();
        ffmpeg::util::log::set_level(ffmpeg::util::log::Level::Error);
    });
}

fn failed(path: &Path, what: &str) -> impl FnOnce(ffmpeg::Error) -> DataError {
    let path = path.to_path_buf();
    let what = what.to_string();
    move |e| DataError::format(path, format!("{what}: {e}"))
}

/// Every frame of a video file's first video stream, in presentation order.
#[derive(Debug, Clone)]
pub struct DecodedVideo {
    pub path: PathBuf,
    /// FFmpeg's name of the stream's codec (`av1`, `h264`, `hevc`, ...).
    pub codec: String,
    pub frames: Vec<Image>,
    /// Presentation time of each frame, seconds from the file's start.
    pub timestamps_s: Vec<f64>,
    /// The stream's duration as the container states it (what players and other demuxers
    /// show; frames past it are hidden by some), seconds.
    pub stream_duration_s: f64,
}

impl DecodedVideo {
    /// Index of the frame nearest `time_s`, refused when it is more than `tolerance_s` away.
    pub fn frame_at(&self, time_s: f64, tolerance_s: f64) -> Result<usize, String> {
        let after = self.timestamps_s.partition_point(|&t| t < time_s);
        let nearest = [after.checked_sub(1), Some(after)]
            .into_iter()
            .flatten()
            .filter(|&i| i < self.timestamps_s.len())
            .min_by(|&a, &b| {
                let da = (self.timestamps_s[a] - time_s).abs();
                let db = (self.timestamps_s[b] - time_s).abs();
                da.total_cmp(&db)
            })
            .ok_or_else(|| "holds no frames".to_string())?;
        let gap = (self.timestamps_s[nearest] - time_s).abs();
        // Written so that a NaN time is refused too.
        if gap.is_nan() || gap > tolerance_s {
            return Err(format!(
                "no frame within {tolerance_s} s of {time_s:.6} s (nearest at {:.6} s; the file spans {:.6}..{:.6} s)",
                self.timestamps_s[nearest],
                self.timestamps_s[0],
                self.timestamps_s[self.timestamps_s.len() - 1],
            ));
        }
        Ok(nearest)
    }
}

/// Decodes every frame of `path` to RGB at the stream's own size.
pub fn decode(path: &Path) -> Result<DecodedVideo, DataError> {
    init();
    if !path.exists() {
        return Err(DataError::format(path, "video file missing"));
    }
    let mut input = ffmpeg::format::input(path).map_err(failed(path, "not a readable video file"))?;
    let stream = input
        .streams()
        .best(ffmpeg::media::Type::Video)
        .ok_or_else(|| DataError::format(path, "holds no video stream"))?;
    let stream_index = stream.index();
    let time_base = f64::from(stream.time_base());
    let stream_duration_s = stream.duration() as f64 * time_base;
    let context = ffmpeg::codec::context::Context::from_parameters(stream.parameters())
        .map_err(failed(path, "codec parameters"))?;
    let mut decoder = context
        .decoder()
        .video()
        .map_err(failed(path, "no decoder for its codec"))?;
    let codec = decoder
        .codec()
        .map_or_else(|| format!("{:?}", decoder.id()), |c| c.name().to_string());
    let mut out = DecodedVideo {
        path: path.to_path_buf(),
        codec,
        frames: Vec::new(),
        timestamps_s: Vec::new(),
        stream_duration_s,
    };
    let mut to_rgb: Option<scaling::Context> = None;
    let mut receive =
        |decoder: &mut ffmpeg::decoder::Video, out: &mut DecodedVideo| -> Result<(), DataError> {
            let mut frame = VideoFrame::empty();
            while decoder.receive_frame(&mut frame).is_ok() {
                let pts = frame.timestamp().or(frame.pts()).ok_or_else(|| {
                    DataError::format(path, format!("frame {} has no timestamp", out.frames.len()))
                })?;
                let scaler = match &mut to_rgb {
                    Some(s) => s,
                    None => to_rgb.insert(
                        scaling::Context::get(
                            frame.format(),
                            frame.width(),
                            frame.height(),
                            Pixel::RGB24,
                            frame.width(),
                            frame.height(),
                            scaling::Flags::BILINEAR,
                        )
                        .map_err(failed(path, "colour conversion"))?,
                    ),
                };
                let mut rgb = VideoFrame::empty();
                scaler
                    .run(&frame, &mut rgb)
                    .map_err(failed(path, "colour conversion"))?;
                out.frames.push(packed_rgb(&rgb));
                out.timestamps_s.push(pts as f64 * time_base);
            }
            Ok(())
        };
    for (stream, packet) in input.packets() {
        if stream.index() != stream_index {
            continue;
        }
        decoder.send_packet(&packet).map_err(failed(
            path,
            &format!("decoding packet at pts {:?}", packet.pts()),
        ))?;
        receive(&mut decoder, &mut out)?;
    }
    decoder.send_eof().map_err(failed(path, "flushing the decoder"))?;
    receive(&mut decoder, &mut out)?;
    if out.frames.is_empty() {
        return Err(DataError::format(
            path,
            "decoded no frames (truncated or empty file?)",
        ));
    }
    // Decoders emit presentation order; sort anyway so lookups never depend on it.
    let mut order: Vec<usize> = (0..out.frames.len()).collect();
    order.sort_by(|&a, &b| out.timestamps_s[a].total_cmp(&out.timestamps_s[b]));
    if order.windows(2).any(|w| w[0] > w[1]) {
        out.frames = order.iter().map(|&i| out.frames[i].clone()).collect();
        out.timestamps_s = order.iter().map(|&i| out.timestamps_s[i]).collect();
    }
    Ok(out)
}

/// An RGB24 frame (rows padded to its stride) as a packed image.
fn packed_rgb(frame: &VideoFrame) -> Image {
    let (width, height) = (frame.width() as usize, frame.height() as usize);
    let stride = frame.stride(0);
    let data = frame.data(0);
    let mut rgb = Vec::with_capacity(width * height * 3);
    for row in 0..height {
        rgb.extend_from_slice(&data[row * stride..row * stride + width * 3]);
    }
    Image { width, height, rgb }
}

/// Codecs [`VideoEncoder`] writes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum VideoCodec {
    /// LeRobot's default: AV1 through libsvtav1.
    Av1,
    /// H.264 through libx264, when the FFmpeg build has it.
    H264,
}

impl VideoCodec {
    fn encoder_name(self) -> &'static str {
        match self {
            Self::Av1 => "libsvtav1",
            Self::H264 => "libx264",
        }
    }
}

/// Writes frames of one size to an mp4 file, one frame per `1 / fps` s from time 0.
pub struct VideoEncoder {
    path: PathBuf,
    output: ffmpeg::format::context::Output,
    encoder: ffmpeg::encoder::Video,
    to_yuv: scaling::Context,
    /// (H, W).
    size: [usize; 2],
    fps: u32,
    stream_time_base: ffmpeg::Rational,
    frames: usize,
}

impl std::fmt::Debug for VideoEncoder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("VideoEncoder")
            .field("path", &self.path)
            .field("size", &self.size)
            .field("frames", &self.frames)
            .finish()
    }
}

impl VideoEncoder {
    /// Opens `path` for (H, W) = `size` frames at `fps` with LeRobot's options (GOP 2, CRF 30,
    /// and preset 12 for AV1). yuv420p needs an even width and height.
    pub fn create(path: &Path, size: [usize; 2], fps: u32, codec: VideoCodec) -> Result<Self, DataError> {
        init();
        let [height, width] = size;
        if height % 2 != 0 || width % 2 != 0 || height == 0 || width == 0 {
            return Err(DataError::format(
                path,
                format!("video frames must have an even, non-zero size for yuv420p, got {height}x{width}"),
            ));
        }
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent).map_err(DataError::io(parent))?;
        }
        let name = codec.encoder_name();
        let found = ffmpeg::encoder::find_by_name(name)
            .ok_or_else(|| DataError::format(path, format!("this FFmpeg has no `{name}` encoder")))?;
        let mut output = ffmpeg::format::output(path).map_err(failed(path, "opening the output"))?;
        let global_header = output
            .format()
            .flags()
            .contains(ffmpeg::format::Flags::GLOBAL_HEADER);
        let mut stream = output
            .add_stream(found)
            .map_err(failed(path, "adding the stream"))?;
        let mut setup = ffmpeg::codec::context::Context::new_with_codec(found)
            .encoder()
            .video()
            .map_err(failed(path, name))?;
        let time_base = ffmpeg::Rational::new(1, fps as i32);
        setup.set_width(width as u32);
        setup.set_height(height as u32);
        setup.set_format(Pixel::YUV420P);
        setup.set_time_base(time_base);
        setup.set_frame_rate(Some(ffmpeg::Rational::new(fps as i32, 1)));
        setup.set_gop(2);
        if global_header {
            setup.set_flags(ffmpeg::codec::Flags::GLOBAL_HEADER);
        }
        let mut options = ffmpeg::Dictionary::new();
        options.set("crf", "30");
        if codec == VideoCodec::Av1 {
            options.set("preset", "12");
        }
        let encoder = {
            // Openings are rare: one at a time. SVT-AV1 1.4 (Debian 12) segfaulted in
            // svt_av1_enc_init_handle in about 1 of 100 runs of two unit tests that each encoded
            // in their own thread (core dumps, twice); 900 openings in one or two threads alone
            // did not reproduce it, so the cause is open. This lock did not remove it; the tests
            // now encode in one thread.
            static OPENING: std::sync::Mutex<()> = std::sync::Mutex::new(());
            let _one_at_a_time = OPENING.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
            setup
                .open_with(options)
                .map_err(failed(path, &format!("opening {name}")))?
        };
        stream.set_parameters(&encoder);
        stream.set_time_base(time_base);
        output
            .write_header()
            .map_err(failed(path, "writing the header"))?;
        let stream_time_base = output.stream(0).map(|s| s.time_base()).unwrap_or(time_base);
        let to_yuv = scaling::Context::get(
            Pixel::RGB24,
            width as u32,
            height as u32,
            Pixel::YUV420P,
            width as u32,
            height as u32,
            scaling::Flags::BILINEAR,
        )
        .map_err(failed(path, "colour conversion"))?;
        Ok(Self {
            path: path.to_path_buf(),
            output,
            encoder,
            to_yuv,
            size,
            fps,
            stream_time_base,
            frames: 0,
        })
    }

    /// Frames written so far.
    pub fn frames(&self) -> usize {
        self.frames
    }

    /// Seconds of video written so far (the next frame's presentation time).
    pub fn duration_s(&self) -> f64 {
        self.frames as f64 / f64::from(self.fps)
    }

    /// Appends one frame.
    pub fn push(&mut self, image: &Image) -> Result<(), DataError> {
        let [height, width] = self.size;
        if [image.height, image.width] != self.size || image.rgb.len() != height * width * 3 {
            return Err(DataError::format(
                &self.path,
                format!(
                    "frame {} is {}x{}, the video is {height}x{width}",
                    self.frames, image.height, image.width
                ),
            ));
        }
        let mut rgb = VideoFrame::new(Pixel::RGB24, width as u32, height as u32);
        let stride = rgb.stride(0);
        let data = rgb.data_mut(0);
        for row in 0..height {
            data[row * stride..row * stride + width * 3]
                .copy_from_slice(&image.rgb[row * width * 3..(row + 1) * width * 3]);
        }
        let mut yuv = VideoFrame::empty();
        self.to_yuv
            .run(&rgb, &mut yuv)
            .map_err(failed(&self.path, "colour conversion"))?;
        yuv.set_pts(Some(self.frames as i64));
        self.encoder
            .send_frame(&yuv)
            .map_err(failed(&self.path, &format!("encoding frame {}", self.frames)))?;
        self.frames += 1;
        self.write_packets()
    }

    fn write_packets(&mut self) -> Result<(), DataError> {
        let mut packet = ffmpeg::Packet::empty();
        while self.encoder.receive_packet(&mut packet).is_ok() {
            packet.set_stream(0);
            // Every frame lasts 1 / fps: without a duration the mp4 muxer's edit list ends at
            // the last frame's start and demuxers drop that frame.
            packet.set_duration(1);
            packet.rescale_ts(ffmpeg::Rational::new(1, self.fps as i32), self.stream_time_base);
            packet
                .write_interleaved(&mut self.output)
                .map_err(failed(&self.path, "writing a packet"))?;
        }
        Ok(())
    }

    /// Flushes the encoder and writes the file's index.
    pub fn finish(mut self) -> Result<PathBuf, DataError> {
        self.encoder
            .send_eof()
            .map_err(failed(&self.path, "flushing the encoder"))?;
        self.write_packets()?;
        self.output
            .write_trailer()
            .map_err(failed(&self.path, "writing the trailer"))?;
        Ok(self.path)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A smooth test picture that moves with `t` (codecs keep smooth content close).
    fn picture(t: usize, [h, w]: [usize; 2]) -> Image {
        let mut rgb = Vec::with_capacity(h * w * 3);
        for y in 0..h {
            for x in 0..w {
                rgb.push(((x * 255) / w) as u8);
                rgb.push(((y * 255) / h) as u8);
                rgb.push(((t * 40 + x + y) % 256) as u8);
            }
        }
        Image {
            width: w,
            height: h,
            rgb,
        }
    }

    fn round_trip(codec: VideoCodec) -> (DecodedVideo, Vec<Image>) {
        let dir = std::env::temp_dir().join(format!("sp-video-{codec:?}-{}", std::process::id()));
        let path = dir.join("clip.mp4");
        let size = [64, 96];
        let frames: Vec<Image> = (0..6).map(|t| picture(t, size)).collect();
        let mut encoder = VideoEncoder::create(&path, size, 10, codec).expect("encoder");
        for f in &frames {
            encoder.push(f).expect("push");
        }
        assert_eq!(encoder.duration_s(), 0.6);
        encoder.finish().expect("finish");
        let decoded = decode(&path).expect("decode");
        std::fs::remove_dir_all(&dir).ok();
        (decoded, frames)
    }

    /// One test, so that encoders never run in two test threads at once (see the lock in
    /// `VideoEncoder::create`).
    #[test]
    fn round_trips_keep_frames_times_and_pixels_and_truncated_files_are_refused() {
        round_trips_keep_frames_times_and_pixels();
        truncated_files_are_refused_with_their_path();
    }

    fn truncated_files_are_refused_with_their_path() {
        let (_, frames) = (0, vec![picture(0, [64, 64]); 4]);
        let dir = std::env::temp_dir().join(format!("sp-video-trunc-{}", std::process::id()));
        let path = dir.join("clip.mp4");
        let mut encoder = VideoEncoder::create(&path, [64, 64], 10, VideoCodec::Av1).expect("encoder");
        for f in &frames {
            encoder.push(f).expect("push");
        }
        encoder.finish().expect("finish");
        let bytes = std::fs::read(&path).expect("read");
        std::fs::write(&path, &bytes[..bytes.len() / 2]).expect("truncate");
        let e = decode(&path).unwrap_err().to_string();
        std::fs::remove_dir_all(&dir).ok();
        assert!(e.contains("clip.mp4"), "{e}");
    }

    fn round_trips_keep_frames_times_and_pixels() {
        for (codec, decoder) in [(VideoCodec::Av1, "libdav1d"), (VideoCodec::H264, "h264")] {
            let (decoded, frames) = round_trip(codec);
            assert_eq!(decoded.codec, decoder);
            assert_eq!(decoded.frames.len(), frames.len(), "{codec:?}");
            // The container covers the last frame too (else other demuxers drop it).
            assert!(
                (decoded.stream_duration_s - 0.6).abs() < 1e-9,
                "{codec:?}: {}",
                decoded.stream_duration_s
            );
            for (t, (&ts, (got, want))) in decoded
                .timestamps_s
                .iter()
                .zip(decoded.frames.iter().zip(&frames))
                .enumerate()
            {
                assert!(
                    (ts - t as f64 / 10.0).abs() < 1e-9,
                    "{codec:?} frame {t} at {ts} s"
                );
                assert_eq!([got.height, got.width], [64, 96]);
                let error = got.mean_abs_difference(want);
                assert!(error < 6.0, "{codec:?} frame {t}: mean abs error {error}");
            }
            assert_eq!(decoded.frame_at(0.3, 1e-4), Ok(3));
            assert!(
                decoded
                    .frame_at(0.35, 1e-4)
                    .unwrap_err()
                    .contains("no frame within")
            );
        }
    }

    #[test]
    fn odd_sizes_and_missing_files_are_named() {
        let path = std::env::temp_dir().join("sp-video-odd.mp4");
        let e = VideoEncoder::create(&path, [63, 64], 10, VideoCodec::Av1).unwrap_err();
        assert!(e.to_string().contains("even"), "{e}");
        let e = decode(Path::new("/nonexistent/file-000.mp4")).unwrap_err();
        assert!(
            e.to_string()
                .contains("/nonexistent/file-000.mp4: video file missing"),
            "{e}"
        );
    }
}
