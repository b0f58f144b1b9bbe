//! Rerun recordings (`.rrd`, rerun SDK 0.36; open with the rerun viewer 0.36.x) of dataset
//! episodes and evaluation rollouts, one recording per episode as LeRobot's dataset visualiser
//! writes them: timelines `frame_index` (the step) and `timestamp` (seconds); each camera as an
//! image under its key, depth as a depth image in metres, `state` and `action` as scalar series
//! named after the dataset's names; for rollouts, every chunk the policy returned as a 3-D path
//! of its target positions (`policy/chunk`) over the gripper's path so far
//! (`policy/gripper_path`) when the actions are poses (`target_x`, `target_y`, `target_z`).

use std::path::Path;

use anyhow::Context;
use sp_data::{DatasetSpec, DepthImage, Episode, Image};
use sp_eval::RecordedRollout;

/// An open recording.
pub struct Recording {
    stream: rerun::RecordingStream,
}

impl Recording {
    /// A recording named `app` written to `path`.
    pub fn create(app: &str, path: &Path) -> anyhow::Result<Self> {
        let stream = rerun::RecordingStreamBuilder::new(
            rerun::external::re_log_types::ApplicationId::new_or_unknown(app),
        )
        .save(path)
        .with_context(|| format!("creating {}", path.display()))?;
        Ok(Self { stream })
    }

    /// Names the series of `entity` (static).
    fn names(&self, entity: &str, names: &[String]) -> anyhow::Result<()> {
        self.stream.log_static(
            entity,
            &rerun::SeriesLines::new().with_names(names.iter().cloned()),
        )?;
        Ok(())
    }

    fn at(&self, frame_index: usize, seconds: f64) {
        self.stream.set_time_sequence("frame_index", frame_index as i64);
        self.stream.set_duration_secs("timestamp", seconds);
    }

    fn image(&self, entity: &str, image: &Image) -> anyhow::Result<()> {
        let size = [image.width as u32, image.height as u32];
        self.stream
            .log(entity, &rerun::Image::from_rgb24(image.rgb.clone(), size))?;
        Ok(())
    }

    fn depth(&self, entity: &str, depth: &DepthImage) -> anyhow::Result<()> {
        let bytes: Vec<u8> = depth.millimetres.iter().flat_map(|v| v.to_le_bytes()).collect();
        let size = [depth.width as u32, depth.height as u32];
        let image =
            rerun::DepthImage::from_data_type_and_bytes(bytes, size, rerun::datatypes::ChannelDatatype::U16)
                .with_meter(1000.0)
                .with_colormap(rerun::components::Colormap::Viridis);
        self.stream.log(entity, &image)?;
        Ok(())
    }

    fn scalars(&self, entity: &str, values: &[f32]) -> anyhow::Result<()> {
        self.stream
            .log(entity, &rerun::Scalars::new(values.iter().map(|&v| f64::from(v))))?;
        Ok(())
    }

    fn path(&self, entity: &str, points: Vec<[f32; 3]>, colour: [u8; 3]) -> anyhow::Result<()> {
        let strip = rerun::LineStrips3D::new([points])
            .with_colors([rerun::Color::from_rgb(colour[0], colour[1], colour[2])])
            .with_radii([0.002]);
        self.stream.log(entity, &strip)?;
        Ok(())
    }

    /// Writes what is buffered and closes the file.
    pub fn finish(self) -> anyhow::Result<()> {
        self.stream.flush_blocking()?;
        Ok(())
    }
}

/// The first three values of each pose, when `names` says the vectors are poses.
fn positions(names: &[String], vectors: &[Vec<f32>]) -> Option<Vec<[f32; 3]>> {
    let xyz = names.len() >= 3
        && ["x", "y", "z"]
            .iter()
            .zip(names)
            .all(|(axis, n)| n.ends_with(&format!("_{axis}")));
    xyz.then(|| vectors.iter().map(|v| [v[0], v[1], v[2]]).collect())
}

/// Episode `index` of a dataset with `spec` as the recording `path`.
pub fn write_episode(path: &Path, app: &str, spec: &DatasetSpec, episode: &Episode) -> anyhow::Result<()> {
    let rec = Recording::create(app, path)?;
    rec.names("state", &spec.state_names)?;
    rec.names("action", &spec.action_names)?;
    for (i, frame) in episode.frames.iter().enumerate() {
        rec.at(i, f64::from(frame.timestamp));
        for (camera, image) in spec.cameras.iter().zip(&frame.images) {
            rec.image(&camera.key, image)?;
        }
        for (camera, depth) in spec.depth_cameras.iter().zip(&frame.depths) {
            rec.depth(&camera.key, depth)?;
        }
        rec.scalars("state", &frame.state)?;
        rec.scalars("action", &frame.action)?;
    }
    rec.finish()
}

/// A recorded evaluation rollout as the recording `path`: the left external frames, the states,
/// the actions taken, and each chunk where the policy returned it.
pub fn write_rollout(
    path: &Path,
    app: &str,
    rollout: &RecordedRollout,
    (state_names, action_names): (&[String], &[String]),
    fps: f64,
) -> anyhow::Result<()> {
    let rec = Recording::create(app, path)?;
    rec.names("state", state_names)?;
    rec.names("action", action_names)?;
    let gripper = positions(state_names, &rollout.states);
    for (i, (frame, state)) in rollout.frames.iter().zip(&rollout.states).enumerate() {
        rec.at(i, i as f64 / fps);
        rec.image("observation.images.left", frame)?;
        rec.scalars("state", state)?;
        if let Some(path) = &gripper {
            rec.path("policy/gripper_path", path[..=i].to_vec(), [80, 160, 255])?;
        }
    }
    for chunk in &rollout.chunks {
        for (k, action) in chunk.actions.iter().enumerate() {
            rec.at(chunk.step + k, (chunk.step + k) as f64 / fps);
            rec.scalars("action", action)?;
        }
        if let Some(targets) = positions(action_names, &chunk.actions) {
            rec.at(chunk.step, chunk.step as f64 / fps);
            rec.path("policy/chunk", targets, [255, 140, 0])?;
        }
    }
    rec.finish()
}
