//! The frames of a LeRobot v3 dataset's video cameras, looked up as LeRobot does: episode `e`
//! of camera `key` lives in `videos/<key>/chunk-C/file-F.mp4` (meta/episodes' `videos/<key>/
//! chunk_index` and `file_index`) from `videos/<key>/from_timestamp` on; its frame with data
//! timestamp `t` is the decoded frame nearest `from_timestamp + t`, which must lie within
//! [`TIMESTAMP_TOLERANCE_S`]. Each file is decoded once, files in parallel.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use super::reader::{TIMESTAMP_TOLERANCE_S, column, float64s, for_batches, integers, parquet_files};
use super::schema::Info;
use super::schema::{V21, fill_path};
use crate::video::{DecodedVideo, decode};
use crate::{DataError, Episode, ImageStorage};

/// Where one episode of one video camera starts.
#[derive(Debug, Clone, Copy)]
struct Placement {
    episode: usize,
    from_timestamp_s: f64,
}

/// The episode rows of meta/episodes/*/*.parquet, sorted by `episode_index`, with the columns
/// `wanted` (float64 or int64) read as f64.
fn episode_columns(root: &Path, wanted: &[String]) -> Result<Vec<Vec<f64>>, DataError> {
    let mut rows: Vec<(i64, Vec<f64>)> = Vec::new();
    for path in parquet_files(&root.join("meta/episodes"))? {
        for_batches(&path, |batch, at| {
            let index = integers(column(batch, &path, "episode_index")?, at, "episode_index")?;
            let values = wanted
                .iter()
                .map(|key| float64s(column(batch, &path, key)?, at, key))
                .collect::<Result<Vec<_>, _>>()?;
            for (row, episode) in index.into_iter().enumerate() {
                rows.push((episode, values.iter().map(|v| v[row]).collect()));
            }
            Ok(())
        })?;
    }
    rows.sort_by_key(|(e, _)| *e);
    Ok(rows.into_iter().map(|(_, v)| v).collect())
}

/// Which episodes each video file holds, per camera slot: v3.0 from meta/episodes' `videos/<key>/
/// {chunk_index, file_index, from_timestamp}`.
fn placements_v30(
    root: &Path,
    template: &str,
    video_cameras: &[(usize, &str)],
    episodes: usize,
) -> Result<Files, DataError> {
    let wanted: Vec<String> = video_cameras
        .iter()
        .flat_map(|(_, key)| {
            ["chunk_index", "file_index", "from_timestamp"].map(|c| format!("videos/{key}/{c}"))
        })
        .collect();
    let rows = episode_columns(root, &wanted)?;
    if rows.len() != episodes {
        return Err(DataError::format(
            root.join("meta/episodes"),
            format!("lists {} episodes, the data files hold {episodes}", rows.len()),
        ));
    }
    let mut files = Files::new();
    for (episode, row) in rows.iter().enumerate() {
        for (c, (slot, key)) in video_cameras.iter().enumerate() {
            let [chunk, file, from] = [row[3 * c], row[3 * c + 1], row[3 * c + 2]];
            let fields = [
                ("video_key", key.to_string()),
                ("chunk_index", (chunk as usize).to_string()),
                ("file_index", (file as usize).to_string()),
            ];
            let path = video_path(root, template, &fields)?;
            files.entry((*slot, path)).or_default().push(Placement {
                episode,
                from_timestamp_s: from,
            });
        }
    }
    Ok(files)
}

/// v2.1: one file per episode and camera, `videos/chunk-{episode_chunk}/{key}/episode_{index}.mp4`,
/// timestamps from 0.
fn placements_v21(
    root: &Path,
    info: &Info,
    template: &str,
    video_cameras: &[(usize, &str)],
    episodes: usize,
) -> Result<Files, DataError> {
    let mut files = Files::new();
    for episode in 0..episodes {
        for (slot, key) in video_cameras {
            let fields = [
                ("video_key", key.to_string()),
                ("episode_chunk", (episode / info.chunks_size.max(1)).to_string()),
                ("episode_index", episode.to_string()),
            ];
            let path = video_path(root, template, &fields)?;
            files.entry((*slot, path)).or_default().push(Placement {
                episode,
                from_timestamp_s: 0.0,
            });
        }
    }
    Ok(files)
}

/// Episodes of each (camera slot, video file).
type Files = BTreeMap<(usize, PathBuf), Vec<Placement>>;

fn video_path(root: &Path, template: &str, fields: &[(&str, String)]) -> Result<PathBuf, DataError> {
    let fields: Vec<(&str, &str)> = fields.iter().map(|(k, v)| (*k, v.as_str())).collect();
    let relative = fill_path(template, &fields)
        .map_err(|e| DataError::key(root.join("meta/info.json"), "video_path", e))?;
    Ok(root.join(relative))
}

/// Replaces the placeholder images of `cameras`' video streams (index into each frame's
/// `images`) with their decoded frames.
pub(super) fn attach(
    root: &Path,
    info: &Info,
    video_cameras: &[(usize, &str)],
    episodes: &mut [Episode],
) -> Result<(), DataError> {
    if video_cameras.is_empty() {
        return Ok(());
    }
    let template = info.video_path.clone().ok_or_else(|| {
        DataError::key(
            root.join("meta/info.json"),
            "video_path",
            "missing, and the dataset has video features",
        )
    })?;
    let files = if info.codebase_version == V21 {
        placements_v21(root, info, &template, video_cameras, episodes.len())?
    } else {
        placements_v30(root, &template, video_cameras, episodes.len())?
    };
    let jobs: Vec<(&(usize, PathBuf), &Vec<Placement>)> = files.iter().collect();
    let workers = std::thread::available_parallelism()
        .map_or(1, |n| n.get())
        .min(jobs.len());
    let next = std::sync::atomic::AtomicUsize::new(0);
    let (send, receive) = std::sync::mpsc::sync_channel::<(usize, Result<DecodedVideo, DataError>)>(workers);
    std::thread::scope(|scope| -> Result<(), DataError> {
        for _ in 0..workers {
            let (send, next, jobs) = (send.clone(), &next, &jobs);
            scope.spawn(move || {
                loop {
                    let job = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    let Some(((_, path), _)) = jobs.get(job) else {
                        break;
                    };
                    if send.send((job, decode(path))).is_err() {
                        break;
                    }
                }
            });
        }
        drop(send);
        for (job, decoded) in receive {
            let ((slot, _), placements) = jobs[job];
            let video = match decoded {
                Ok(video) => video,
                Err(e) => {
                    // Stop the other workers before returning the first error.
                    next.store(jobs.len(), std::sync::atomic::Ordering::Relaxed);
                    return Err(e);
                }
            };
            for placement in placements {
                place(&video, *slot, *placement, &mut episodes[placement.episode])?;
            }
        }
        Ok(())
    })
}

/// Fills camera `slot` of every frame of `episode` from `video`.
fn place(video: &DecodedVideo, slot: usize, at: Placement, episode: &mut Episode) -> Result<(), DataError> {
    for (t, frame) in episode.frames.iter_mut().enumerate() {
        let time = at.from_timestamp_s + f64::from(frame.timestamp);
        let index = video.frame_at(time, TIMESTAMP_TOLERANCE_S).map_err(|e| {
            DataError::format(
                &video.path,
                format!(
                    "episode {}, frame {t} (timestamp {} s from {} s): {e}",
                    at.episode, frame.timestamp, at.from_timestamp_s
                ),
            )
        })?;
        let image = &video.frames[index];
        let wanted = &mut frame.images[slot];
        if [image.height, image.width] != [wanted.height, wanted.width] {
            return Err(DataError::format(
                &video.path,
                format!(
                    "frames are {}x{}, info.json says {}x{}",
                    image.height, image.width, wanted.height, wanted.width
                ),
            ));
        }
        wanted.rgb.clone_from(&image.rgb);
    }
    Ok(())
}

/// (index into `images`, key) of every video camera of `cameras`.
pub(super) fn video_slots(cameras: &[crate::CameraSpec]) -> Vec<(usize, &str)> {
    cameras
        .iter()
        .enumerate()
        .filter(|(_, c)| c.storage == ImageStorage::Video)
        .map(|(i, c)| (i, c.key.as_str()))
        .collect()
}
