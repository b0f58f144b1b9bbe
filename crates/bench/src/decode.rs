//! `stereopolicy bench decode`: how fast camera video decodes here, and what encoding costs.
//! Frames are the built-in benchmark's own renders (the front-left camera over expert episodes
//! of `reach`), encoded with LeRobot's options (GOP 2, CRF 30; preset 12 for AV1) and decoded
//! whole with FFmpeg, as `LeRobotDataset::open` decodes a video camera. Rows per (codec, size):
//! decode frames/s (median over repeats), encode frames/s, bytes per frame against PNG, and the
//! round-trip error (mean absolute difference per channel, 0..255).

use std::time::Instant;

use sp_data::Image;
use sp_data::video::{VideoCodec, VideoEncoder, decode};
use sp_sim::{Env, EnvConfig, RigConfig, TaskKind};

use crate::setup::median;

/// `frames` rendered (H, W) = `size` front-left images of expert `reach` episodes.
fn rendered_frames(size: [usize; 2], frames: usize) -> anyhow::Result<Vec<Image>> {
    let config = EnvConfig {
        rig: RigConfig {
            image_size: size,
            ..RigConfig::default()
        },
        ..EnvConfig::new(TaskKind::Reach)
    };
    let mut env = Env::new(&config, 0)?;
    if !env.can_render() {
        anyhow::bail!("no EGL renderer on this machine: the benchmark decodes rendered frames");
    }
    let (mut out, mut seed) = (Vec::with_capacity(frames), 0);
    while out.len() < frames {
        let action = env.expert_action();
        let step = env.step(&action)?;
        out.push(step.observation.frames[0].left.clone());
        if step.done {
            seed += 1;
            env = Env::next(Some(env), &config, seed)?;
        }
    }
    Ok(out)
}

/// Mean absolute difference per channel value over frames of one size.
fn mean_abs_error(a: &[Image], b: &[Image]) -> f64 {
    let each: f64 = a.iter().zip(b).map(|(x, y)| x.mean_abs_difference(y)).sum();
    each / a.len().max(1) as f64
}

pub fn run(sizes: &[usize], frames: usize, repeats: usize) -> anyhow::Result<()> {
    let dir = std::env::temp_dir().join(format!("sp-bench-decode-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    println!(
        "benchmark video decode: {frames} rendered reach frames per clip, LeRobot's encoder options, median of {repeats} whole-file decodes (FFmpeg's default decoder threading)"
    );
    println!(
        "| codec | size | decode frames/s | encode frames/s | bytes/frame | PNG bytes/frame | mean abs error |"
    );
    println!("|---|---|---|---|---|---|---|");
    for &side in sizes {
        let size = [side, side];
        let images = rendered_frames(size, frames)?;
        let png_bytes = images.iter().map(|i| i.encode_png().len()).sum::<usize>() as f64 / frames as f64;
        for (codec, name) in [
            (VideoCodec::Av1, "AV1 (libsvtav1 / libdav1d)"),
            (VideoCodec::H264, "H.264 (libx264 / h264)"),
        ] {
            let path = dir.join(format!("{codec:?}-{side}.mp4"));
            let _cleanup = RemoveOnDrop(&path);
            let start = Instant::now();
            let mut encoder = VideoEncoder::create(&path, size, 10, codec)?;
            for image in &images {
                encoder.push(image)?;
            }
            encoder.finish()?;
            let encode_rate = frames as f64 / start.elapsed().as_secs_f64();
            let bytes = std::fs::metadata(&path)?.len() as f64 / frames as f64;
            let mut rates = Vec::with_capacity(repeats);
            let mut decoded = Vec::new();
            for _ in 0..repeats.max(1) {
                let start = Instant::now();
                decoded = decode(&path)?.frames;
                rates.push(decoded.len() as f64 / start.elapsed().as_secs_f64());
            }
            anyhow::ensure!(
                decoded.len() == frames,
                "{}: decoded {} of {frames} frames",
                path.display(),
                decoded.len()
            );
            println!(
                "| {name} | {side}x{side} | {:.0} | {encode_rate:.0} | {bytes:.0} | {png_bytes:.0} | {:.2} |",
                median(rates),
                mean_abs_error(&decoded, &images)
            );
        }
    }
    std::fs::remove_dir(&dir).ok();
    Ok(())
}

/// Removes a file when dropped (the bench's clips, on success and on error).
struct RemoveOnDrop<'a>(&'a std::path::Path);

impl Drop for RemoveOnDrop<'_> {
    fn drop(&mut self) {
        std::fs::remove_file(self.0).ok();
    }
}
