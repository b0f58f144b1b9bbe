//! The video cameras of a dataset being written: one mp4 file series per camera
//! (`videos/<key>/chunk-000/file-NNN.mp4`), episodes appended back to back, a new file once one
//! passes LeRobot's 200 MB; each episode's place in its file is recorded for meta/episodes.

use std::path::Path;

use super::schema::video_file;
use crate::video::{VideoCodec, VideoEncoder};
use crate::{CameraSpec, DataError, Episode, ImageStorage};

/// Video files are closed after about this many bytes (LeRobot's `video_files_size_in_mb`).
const VIDEO_FILE_BYTES: u64 = 200 << 20;

/// Where one episode of one video camera lies.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct VideoPlacement {
    pub file_index: usize,
    /// Seconds from the file's start of the episode's first frame, and past its last.
    pub from_s: f64,
    pub to_s: f64,
}

#[derive(Debug)]
struct Stream {
    /// Index into each frame's `images`.
    slot: usize,
    key: String,
    size: [usize; 2],
    encoder: Option<VideoEncoder>,
    file_index: usize,
}

#[derive(Debug)]
pub(super) struct VideoStreams {
    streams: Vec<Stream>,
    fps: u32,
}

impl VideoStreams {
    /// The video cameras among `cameras`.
    pub fn new(cameras: &[CameraSpec], fps: u32) -> Self {
        let streams = cameras
            .iter()
            .enumerate()
            .filter(|(_, c)| c.storage == ImageStorage::Video)
            .map(|(slot, c)| Stream {
                slot,
                key: c.key.clone(),
                size: c.size,
                encoder: None,
                file_index: 0,
            })
            .collect();
        Self { streams, fps }
    }

    /// Feature keys of the video cameras, in spec order.
    pub fn keys(&self) -> impl Iterator<Item = &str> {
        self.streams.iter().map(|s| s.key.as_str())
    }

    /// Appends `episode`'s frames to every video camera's open file under `root`; one placement
    /// per video camera.
    pub fn push(&mut self, root: &Path, episode: &Episode) -> Result<Vec<VideoPlacement>, DataError> {
        let fps = self.fps;
        self.streams
            .iter_mut()
            .map(|stream| {
                let path = root.join(video_file(&stream.key, 0, stream.file_index));
                let encoder = match &mut stream.encoder {
                    Some(e) => e,
                    None => {
                        stream
                            .encoder
                            .insert(VideoEncoder::create(&path, stream.size, fps, VideoCodec::Av1)?)
                    }
                };
                let from_s = encoder.duration_s();
                for frame in &episode.frames {
                    encoder.push(&frame.images[stream.slot])?;
                }
                let placement = VideoPlacement {
                    file_index: stream.file_index,
                    from_s,
                    to_s: encoder.duration_s(),
                };
                let written = std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
                if written >= VIDEO_FILE_BYTES {
                    stream.close()?;
                }
                Ok(placement)
            })
            .collect()
    }

    /// Finishes every open file.
    pub fn finish(&mut self) -> Result<(), DataError> {
        self.streams.iter_mut().try_for_each(Stream::close)
    }
}

impl Stream {
    fn close(&mut self) -> Result<(), DataError> {
        if let Some(encoder) = self.encoder.take() {
            encoder.finish()?;
            self.file_index += 1;
        }
        Ok(())
    }
}
