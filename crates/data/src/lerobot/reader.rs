//! Reading a LeRobot v3 dataset into memory, every key, shape and value checked, with errors
//! that name the file and the key.

use std::path::{Path, PathBuf};

use arrow_array::cast::AsArray;
use arrow_array::types::{Float32Type, Float64Type, Int64Type};
use arrow_array::{Array, ArrayRef, RecordBatch};
use arrow_schema::DataType;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;

use super::keys;
use super::schema::{ACTION, CODEBASE_VERSION, Info, STATE, cameras, depth_cameras, vector_names};
use crate::{DataError, DatasetSpec, DepthImage, Episode, Frame, Image};

/// A dataset read into memory.
#[derive(Debug, Clone)]
pub struct LeRobotDataset {
    pub root: PathBuf,
    pub info: Info,
    pub spec: DatasetSpec,
    pub episodes: Vec<Episode>,
}

/// LeRobot's tolerance between a frame's `timestamp` and `frame_index / fps`, in seconds.
pub const TIMESTAMP_TOLERANCE_S: f32 = 1e-4;

/// Where a record batch sits in its data file: errors name the file's row, not the batch's.
#[derive(Debug, Clone, Copy)]
struct Rows<'a> {
    path: &'a Path,
    /// The file row of the batch's first row.
    first: usize,
}

impl Rows<'_> {
    fn bad(&self, key: &str, reason: String) -> DataError {
        DataError::key(self.path, key, reason)
    }

    /// Refuses a column with null cells, naming the first one's file row.
    fn no_nulls(&self, column: &dyn Array, key: &str) -> Result<(), DataError> {
        match (0..column.len()).find(|&i| column.is_null(i)) {
            Some(i) => Err(self.bad(key, format!("row {} is null", self.first + i))),
            None => Ok(()),
        }
    }
}

/// Values of a vector column (fixed-size list, list or large list of f32/f64), row by row.
fn vectors(
    column: &ArrayRef,
    width: usize,
    rows_at: Rows<'_>,
    key: &str,
) -> Result<Vec<Vec<f32>>, DataError> {
    let bad = |reason: String| rows_at.bad(key, reason);
    rows_at.no_nulls(column.as_ref(), key)?;
    let rows: Vec<ArrayRef> = match column.data_type() {
        DataType::FixedSizeList(_, _) => column
            .as_fixed_size_list()
            .iter()
            .map(|r| r.ok_or(()))
            .collect::<Result<_, _>>(),
        DataType::List(_) => column
            .as_list::<i32>()
            .iter()
            .map(|r| r.ok_or(()))
            .collect::<Result<_, _>>(),
        DataType::LargeList(_) => column
            .as_list::<i64>()
            .iter()
            .map(|r| r.ok_or(()))
            .collect::<Result<_, _>>(),
        other => return Err(bad(format!("is {other}, expected a list of floats"))),
    }
    .map_err(|()| bad("has a null row".into()))?;
    rows.iter()
        .enumerate()
        .map(|(i, r)| {
            let i = rows_at.first + i;
            if let Some(j) = (0..r.len()).find(|&j| r.is_null(j)) {
                return Err(bad(format!("row {i}, dimension {j} is null")));
            }
            let values: Vec<f32> = match r.data_type() {
                DataType::Float32 => r.as_primitive::<Float32Type>().values().to_vec(),
                DataType::Float64 => r
                    .as_primitive::<Float64Type>()
                    .values()
                    .iter()
                    .map(|&v| v as f32)
                    .collect(),
                other => return Err(bad(format!("row {i} holds {other}, expected floats"))),
            };
            if values.len() != width {
                return Err(bad(format!(
                    "row {i} has {} values, info.json says {width}",
                    values.len()
                )));
            }
            if let Some(j) = values.iter().position(|v| !v.is_finite()) {
                return Err(bad(format!("row {i}, dimension {j} is {}", values[j])));
            }
            Ok(values)
        })
        .collect()
}

fn integers(column: &ArrayRef, rows: Rows<'_>, key: &str) -> Result<Vec<i64>, DataError> {
    rows.no_nulls(column.as_ref(), key)?;
    match column.data_type() {
        DataType::Int64 => Ok(column.as_primitive::<Int64Type>().values().to_vec()),
        other => Err(rows.bad(key, format!("is {other}, expected int64"))),
    }
}

fn floats(column: &ArrayRef, rows: Rows<'_>, key: &str) -> Result<Vec<f32>, DataError> {
    rows.no_nulls(column.as_ref(), key)?;
    match column.data_type() {
        DataType::Float32 => Ok(column.as_primitive::<Float32Type>().values().to_vec()),
        DataType::Float64 => Ok(column
            .as_primitive::<Float64Type>()
            .values()
            .iter()
            .map(|&v| v as f32)
            .collect()),
        other => Err(rows.bad(key, format!("is {other}, expected a float"))),
    }
}

/// What the cells of a PNG image column decode to.
trait PngCell: Sized {
    fn decode(bytes: &[u8]) -> Result<Self, String>;
    /// (H, W).
    fn size(&self) -> [usize; 2];
}

impl PngCell for Image {
    fn decode(bytes: &[u8]) -> Result<Self, String> {
        Image::decode_png(bytes)
    }
    fn size(&self) -> [usize; 2] {
        [self.height, self.width]
    }
}

impl PngCell for DepthImage {
    fn decode(bytes: &[u8]) -> Result<Self, String> {
        DepthImage::decode_png(bytes)
    }
    fn size(&self) -> [usize; 2] {
        [self.height, self.width]
    }
}

/// PNG images of an image column (`struct {bytes, path}` or plain binary), decoded and sized.
fn pngs<T: PngCell>(
    column: &ArrayRef,
    size: [usize; 2],
    rows: Rows<'_>,
    key: &str,
) -> Result<Vec<T>, DataError> {
    let bad = |reason: String| rows.bad(key, reason);
    let bytes = match column.data_type() {
        DataType::Struct(_) => column
            .as_struct()
            .column_by_name("bytes")
            .ok_or_else(|| bad("image struct has no `bytes` field".into()))?
            .clone(),
        DataType::Binary | DataType::LargeBinary => column.clone(),
        other => return Err(bad(format!("is {other}, expected PNG bytes"))),
    };
    let cells: Vec<Option<&[u8]>> = match bytes.data_type() {
        DataType::Binary => bytes.as_binary::<i32>().iter().collect(),
        DataType::LargeBinary => bytes.as_binary::<i64>().iter().collect(),
        other => return Err(bad(format!("`bytes` is {other}, expected binary"))),
    };
    cells
        .into_iter()
        .enumerate()
        .map(|(i, cell)| {
            let i = rows.first + i;
            let cell = cell.ok_or_else(|| {
                bad(format!(
                    "row {i} has no image bytes (external image paths are not supported)"
                ))
            })?;
            let image = T::decode(cell).map_err(|e| bad(format!("row {i}: {e}")))?;
            let [h, w] = image.size();
            if [h, w] != size {
                return Err(bad(format!(
                    "row {i} is {h}x{w}, info.json says {}x{}",
                    size[0], size[1]
                )));
            }
            Ok(image)
        })
        .collect()
}

fn column<'a>(batch: &'a RecordBatch, path: &Path, key: &str) -> Result<&'a ArrayRef, DataError> {
    batch
        .column_by_name(key)
        .ok_or_else(|| DataError::key(path, key, "column missing from the data file"))
}

fn data_files(root: &Path) -> Result<Vec<PathBuf>, DataError> {
    let data = root.join("data");
    let mut files = Vec::new();
    for chunk in std::fs::read_dir(&data).map_err(DataError::io(&data))? {
        let chunk = chunk.map_err(DataError::io(&data))?.path();
        if !chunk.is_dir() {
            continue;
        }
        for file in std::fs::read_dir(&chunk).map_err(DataError::io(&chunk))? {
            let file = file.map_err(DataError::io(&chunk))?.path();
            if file.extension().is_some_and(|e| e == "parquet") {
                files.push(file);
            }
        }
    }
    files.sort();
    if files.is_empty() {
        return Err(DataError::format(&data, "holds no parquet files"));
    }
    Ok(files)
}

impl LeRobotDataset {
    /// Reads `root`. With `cameras`, only those image and depth keys are read (in that order)
    /// and each must exist; without, every stream is.
    pub fn open(root: &Path, wanted_cameras: Option<&[String]>) -> Result<Self, DataError> {
        let info_path = root.join("meta/info.json");
        let info = read_info(&info_path)?;
        let spec = read_spec(&info, &info_path, wanted_cameras)?;
        let tasks = read_tasks(root)?;
        let mut episodes: Vec<Episode> = Vec::new();
        let mut current = None;
        for path in data_files(root)? {
            let file = std::fs::File::open(&path).map_err(DataError::io(&path))?;
            let reader = ParquetRecordBatchReaderBuilder::try_new(file)
                .and_then(|b| b.build())
                .map_err(|e| DataError::format(&path, e.to_string()))?;
            let mut first = 0;
            for batch in reader {
                let batch = batch.map_err(|e| DataError::format(&path, e.to_string()))?;
                let rows = Rows { path: &path, first };
                append_rows(&batch, rows, &spec, &tasks, &mut current, &mut episodes)?;
                first += batch.num_rows();
            }
        }
        if episodes.len() != info.total_episodes {
            return Err(DataError::key(
                &info_path,
                "total_episodes",
                format!(
                    "says {}, the data files hold {}",
                    info.total_episodes,
                    episodes.len()
                ),
            ));
        }
        Ok(Self {
            root: root.to_path_buf(),
            info,
            spec,
            episodes,
        })
    }

    /// The `<view>` of every stereo pair (`<view>_left` image key), in feature order.
    pub fn stereo_views(&self) -> Vec<String> {
        self.spec
            .cameras
            .iter()
            .filter_map(|c| keys::stereo_view(&c.key).map(str::to_string))
            .collect()
    }
}

/// meta/info.json, refused unless it is LeRobot v3.
fn read_info(info_path: &Path) -> Result<Info, DataError> {
    let text = std::fs::read_to_string(info_path).map_err(DataError::io(info_path))?;
    let info: Info = serde_json::from_str(&text).map_err(|e| DataError::format(info_path, e.to_string()))?;
    if info.codebase_version != CODEBASE_VERSION {
        return Err(DataError::key(
            info_path,
            "codebase_version",
            format!(
                "is {:?}, this reader reads {CODEBASE_VERSION:?}",
                info.codebase_version
            ),
        ));
    }
    Ok(info)
}

/// The streams and vectors `info` declares; only `wanted_cameras` (in their order) when given,
/// each of which must exist.
fn read_spec(
    info: &Info,
    info_path: &Path,
    wanted_cameras: Option<&[String]>,
) -> Result<DatasetSpec, DataError> {
    let mut all_cameras = cameras(&info.features).map_err(|e| DataError::format(info_path, e))?;
    let mut all_depths = depth_cameras(&info.features).map_err(|e| DataError::format(info_path, e))?;
    if let Some(wanted) = wanted_cameras {
        let have: Vec<&str> = all_cameras
            .iter()
            .chain(&all_depths)
            .map(|c| c.key.as_str())
            .collect();
        if let Some(key) = wanted.iter().find(|key| !have.contains(&key.as_str())) {
            return Err(DataError::key(
                info_path,
                key,
                format!("no such camera; the dataset has {have:?}"),
            ));
        }
        for streams in [&mut all_cameras, &mut all_depths] {
            streams.retain(|c| wanted.contains(&c.key));
            streams.sort_by_key(|c| wanted.iter().position(|w| *w == c.key));
        }
    }
    let names = |key: &str| vector_names(&info.features, key).map_err(|e| DataError::key(info_path, key, e));
    Ok(DatasetSpec {
        fps: info.fps,
        robot_type: info.robot_type.clone().unwrap_or_default(),
        cameras: all_cameras,
        depth_cameras: all_depths,
        state_names: names(STATE)?,
        action_names: names(ACTION)?,
    })
}

/// The rows of one record batch of a data file, appended as frames of `episodes`: a new
/// episode where `episode_index` differs from the last row's (`current`, carried across batches
/// and files). Within an episode, `frame_index` must count up from 0 and `timestamp` must be
/// `frame_index / fps` within [`TIMESTAMP_TOLERANCE_S`]; every `task_index` must name a task.
fn append_rows(
    batch: &RecordBatch,
    rows: Rows<'_>,
    spec: &DatasetSpec,
    tasks: &[String],
    current: &mut Option<i64>,
    episodes: &mut Vec<Episode>,
) -> Result<(), DataError> {
    let path = rows.path;
    let state = vectors(column(batch, path, STATE)?, spec.state_names.len(), rows, STATE)?;
    let action = vectors(
        column(batch, path, ACTION)?,
        spec.action_names.len(),
        rows,
        ACTION,
    )?;
    let timestamp = floats(column(batch, path, "timestamp")?, rows, "timestamp")?;
    let frame_index = integers(column(batch, path, "frame_index")?, rows, "frame_index")?;
    let episode_index = integers(column(batch, path, "episode_index")?, rows, "episode_index")?;
    let task_index = integers(column(batch, path, "task_index")?, rows, "task_index")?;
    let mut camera_images = spec
        .cameras
        .iter()
        .map(|c| pngs::<Image>(column(batch, path, &c.key)?, c.size, rows, &c.key).map(Vec::into_iter))
        .collect::<Result<Vec<_>, _>>()?;
    let mut depth_images = spec
        .depth_cameras
        .iter()
        .map(|c| pngs::<DepthImage>(column(batch, path, &c.key)?, c.size, rows, &c.key).map(Vec::into_iter))
        .collect::<Result<Vec<_>, _>>()?;
    for (row, ((state, action), timestamp)) in state.into_iter().zip(action).zip(timestamp).enumerate() {
        let file_row = rows.first + row;
        let episode = episode_index[row];
        if *current != Some(episode) {
            *current = Some(episode);
            let task = usize::try_from(task_index[row])
                .ok()
                .and_then(|t| tasks.get(t))
                .cloned()
                .ok_or_else(|| {
                    rows.bad(
                        "task_index",
                        format!(
                            "row {file_row} (episode {episode}) is {}; meta/tasks.parquet has {} tasks",
                            task_index[row],
                            tasks.len()
                        ),
                    )
                })?;
            episodes.push(Episode {
                task,
                frames: Vec::new(),
            });
        }
        let expected_frame = episodes.last().map_or(0, |e| e.frames.len());
        if frame_index[row] != expected_frame as i64 {
            return Err(rows.bad(
                "frame_index",
                format!(
                    "row {file_row} (episode {episode}) is {}, expected {expected_frame}: frames must be in order",
                    frame_index[row]
                ),
            ));
        }
        let expected_time = expected_frame as f32 / spec.fps.max(1) as f32;
        if (timestamp - expected_time).abs() > TIMESTAMP_TOLERANCE_S {
            return Err(rows.bad(
                "timestamp",
                format!(
                    "row {file_row} (episode {episode}, frame {expected_frame}) is {timestamp} s, \
                     frame_index / fps is {expected_time} s (tolerance {TIMESTAMP_TOLERANCE_S} s)"
                ),
            ));
        }
        let images = camera_images
            .iter_mut()
            .map(|it| it.next().unwrap_or_else(|| unreachable!("one image per row")))
            .collect();
        let depths = depth_images
            .iter_mut()
            .map(|it| it.next().unwrap_or_else(|| unreachable!("one depth map per row")))
            .collect();
        if let Some(e) = episodes.last_mut() {
            e.frames.push(Frame {
                images,
                depths,
                state,
                action,
                timestamp,
            });
        }
    }
    Ok(())
}

/// meta/tasks.parquet: the task strings by task_index (empty when the file is absent).
fn read_tasks(root: &Path) -> Result<Vec<String>, DataError> {
    let path = root.join("meta/tasks.parquet");
    if !path.exists() {
        return Ok(Vec::new());
    }
    let file = std::fs::File::open(&path).map_err(DataError::io(&path))?;
    let reader = ParquetRecordBatchReaderBuilder::try_new(file)
        .and_then(|b| b.build())
        .map_err(|e| DataError::format(&path, e.to_string()))?;
    let mut tasks: Vec<(i64, String)> = Vec::new();
    let mut first = 0;
    for batch in reader {
        let batch = batch.map_err(|e| DataError::format(&path, e.to_string()))?;
        let rows = Rows { path: &path, first };
        first += batch.num_rows();
        let index = integers(column(&batch, &path, "task_index")?, rows, "task_index")?;
        let names = column(&batch, &path, "task")?;
        let names: Vec<String> = match names.data_type() {
            DataType::Utf8 => names
                .as_string::<i32>()
                .iter()
                .map(|s| s.unwrap_or_default().to_string())
                .collect(),
            DataType::LargeUtf8 => names
                .as_string::<i64>()
                .iter()
                .map(|s| s.unwrap_or_default().to_string())
                .collect(),
            other => {
                return Err(DataError::key(
                    &path,
                    "task",
                    format!("is {other}, expected strings"),
                ));
            }
        };
        tasks.extend(index.into_iter().zip(names));
    }
    tasks.sort();
    Ok(tasks.into_iter().map(|(_, t)| t).collect())
}
