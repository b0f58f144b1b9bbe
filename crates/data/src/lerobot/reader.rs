//! Reading a LeRobot v3 dataset into memory, every key, shape and value checked, with errors
//! that name the file and the key.

use std::path::{Path, PathBuf};

use arrow_array::cast::AsArray;
use arrow_array::types::{Float32Type, Float64Type, Int64Type};
use arrow_array::{Array, ArrayRef, RecordBatch};
use arrow_schema::DataType;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;

use super::schema::{ACTION, CODEBASE_VERSION, Info, STATE, V21, cameras, depth_cameras, vector_names};
use crate::{DataError, DatasetSpec, DepthImage, Episode, Frame, Image, ImageStorage};

/// A dataset read into memory.
#[derive(Debug, Clone)]
pub struct LeRobotDataset {
    pub root: PathBuf,
    pub info: Info,
    pub spec: DatasetSpec,
    pub episodes: Vec<Episode>,
}

/// LeRobot's tolerance between a frame's `timestamp` and `frame_index / fps`, in seconds.
pub const TIMESTAMP_TOLERANCE_S: f64 = 1e-4;

/// Where a record batch sits in its data file: errors name the file's row, not the batch's.
#[derive(Debug, Clone, Copy)]
pub(super) struct Rows<'a> {
    pub path: &'a Path,
    /// The file row of the batch's first row.
    pub first: usize,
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

pub(super) fn integers(column: &ArrayRef, rows: Rows<'_>, key: &str) -> Result<Vec<i64>, DataError> {
    rows.no_nulls(column.as_ref(), key)?;
    match column.data_type() {
        DataType::Int64 => Ok(column.as_primitive::<Int64Type>().values().to_vec()),
        other => Err(rows.bad(key, format!("is {other}, expected int64"))),
    }
}

fn floats(column: &ArrayRef, rows: Rows<'_>, key: &str) -> Result<Vec<f32>, DataError> {
    Ok(float64s(column, rows, key)?
        .into_iter()
        .map(|v| v as f32)
        .collect())
}

/// A float or integer column as f64 (timestamps in seconds keep their precision).
pub(super) fn float64s(column: &ArrayRef, rows: Rows<'_>, key: &str) -> Result<Vec<f64>, DataError> {
    rows.no_nulls(column.as_ref(), key)?;
    match column.data_type() {
        DataType::Float32 => Ok(column
            .as_primitive::<Float32Type>()
            .values()
            .iter()
            .map(|&v| f64::from(v))
            .collect()),
        DataType::Float64 => Ok(column.as_primitive::<Float64Type>().values().to_vec()),
        DataType::Int64 => Ok(column
            .as_primitive::<Int64Type>()
            .values()
            .iter()
            .map(|&v| v as f64)
            .collect()),
        other => Err(rows.bad(key, format!("is {other}, expected a number"))),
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

pub(super) fn column<'a>(batch: &'a RecordBatch, path: &Path, key: &str) -> Result<&'a ArrayRef, DataError> {
    batch
        .column_by_name(key)
        .ok_or_else(|| DataError::key(path, key, "column missing from the data file"))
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
        for path in parquet_files(&root.join("data"))? {
            for_batches(&path, |batch, rows| {
                append_rows(batch, rows, &spec, &tasks, &mut current, &mut episodes)
            })?;
        }
        #[cfg(feature = "video")]
        super::video_frames::attach(
            root,
            &info,
            &super::video_frames::video_slots(&spec.cameras),
            &mut episodes,
        )?;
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

    /// Reads `root` with its stereo pairs named by `mapping` (see [`crate::stereo_mapping`]);
    /// an empty mapping reads the dataset as written (our key convention).
    pub fn open_mapped(root: &Path, mapping: &crate::StereoMapping) -> Result<Self, DataError> {
        if mapping.is_empty() {
            return Self::open(root, None);
        }
        let keys = mapping.source_keys().map_err(DataError::Invalid)?;
        let mut dataset = Self::open(root, Some(&keys))?;
        mapping.apply(&mut dataset.spec.cameras, &mut dataset.episodes)?;
        Ok(dataset)
    }

    /// The `<view>` of every stereo pair (`<view>_left` image key), in feature order.
    pub fn stereo_views(&self) -> Vec<String> {
        self.spec.stereo_views()
    }
}

/// What a dataset's metadata says, read without its data files or videos.
#[derive(Debug, Clone)]
pub struct LeRobotMetadata {
    pub info: Info,
    pub spec: DatasetSpec,
    pub tasks: Vec<String>,
    /// Frames per episode (meta/episodes' `length`), in episode order.
    pub episode_lengths: Vec<usize>,
    /// meta/stats.json as written (absent: `None`).
    pub stats: Option<serde_json::Value>,
}

impl LeRobotMetadata {
    /// Reads meta/info.json, meta/tasks.parquet, meta/episodes and meta/stats.json of `root`.
    pub fn read(root: &Path) -> Result<Self, DataError> {
        let info_path = root.join("meta/info.json");
        let info = read_info(&info_path)?;
        let spec = read_spec(&info, &info_path, None)?;
        let tasks = read_tasks(root)?;
        let episode_lengths = read_episode_lengths(root)?;
        let stats_path = root.join("meta/stats.json");
        let stats = match std::fs::read_to_string(&stats_path) {
            Ok(text) => {
                Some(serde_json::from_str(&text).map_err(|e| DataError::format(&stats_path, e.to_string()))?)
            }
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => None,
            Err(e) => return Err(DataError::io(&stats_path)(e)),
        };
        Ok(Self {
            info,
            spec,
            tasks,
            episode_lengths,
            stats,
        })
    }
}

/// The objects of a jsonl file, one per line (blank lines skipped).
fn jsonl(path: &Path) -> Result<Vec<serde_json::Value>, DataError> {
    let text = std::fs::read_to_string(path).map_err(DataError::io(path))?;
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| {
            serde_json::from_str(l).map_err(|e| DataError::format(path, format!("line {}: {e}", i + 1)))
        })
        .collect()
}

/// An integer field of a jsonl object, named by file, line and key when missing.
fn jsonl_integer(path: &Path, line: usize, object: &serde_json::Value, key: &str) -> Result<i64, DataError> {
    object[key]
        .as_i64()
        .ok_or_else(|| DataError::key(path, key, format!("line {}: missing or not an integer", line + 1)))
}

/// `length` of every episode, by `episode_index`: meta/episodes/*/*.parquet (v3.0) or
/// meta/episodes.jsonl (v2.1).
fn read_episode_lengths(root: &Path) -> Result<Vec<usize>, DataError> {
    let mut rows: Vec<(i64, i64)> = Vec::new();
    let v21 = root.join("meta/episodes.jsonl");
    if v21.is_file() {
        for (line, object) in jsonl(&v21)?.iter().enumerate() {
            rows.push((
                jsonl_integer(&v21, line, object, "episode_index")?,
                jsonl_integer(&v21, line, object, "length")?,
            ));
        }
        rows.sort();
        return Ok(rows.into_iter().map(|(_, n)| n.max(0) as usize).collect());
    }
    for path in parquet_files(&root.join("meta/episodes"))? {
        for_batches(&path, |batch, at| {
            let index = integers(column(batch, &path, "episode_index")?, at, "episode_index")?;
            let length = integers(column(batch, &path, "length")?, at, "length")?;
            rows.extend(index.into_iter().zip(length));
            Ok(())
        })?;
    }
    rows.sort();
    Ok(rows.into_iter().map(|(_, n)| n.max(0) as usize).collect())
}

/// The parquet files of `<dir>/chunk-*/`, sorted.
pub(super) fn parquet_files(dir: &Path) -> Result<Vec<PathBuf>, DataError> {
    let mut files = Vec::new();
    for chunk in std::fs::read_dir(dir).map_err(DataError::io(dir))? {
        let chunk = chunk.map_err(DataError::io(dir))?.path();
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
        return Err(DataError::format(dir, "holds no parquet files"));
    }
    Ok(files)
}

/// Calls `each` with every record batch of the parquet file `path` and where it sits.
pub(super) fn for_batches(
    path: &Path,
    mut each: impl FnMut(&RecordBatch, Rows<'_>) -> Result<(), DataError>,
) -> Result<(), DataError> {
    let file = std::fs::File::open(path).map_err(DataError::io(path))?;
    let reader = ParquetRecordBatchReaderBuilder::try_new(file)
        .and_then(|b| b.build())
        .map_err(|e| DataError::format(path, e.to_string()))?;
    let mut first = 0;
    for batch in reader {
        let batch = batch.map_err(|e| DataError::format(path, e.to_string()))?;
        each(&batch, Rows { path, first })?;
        first += batch.num_rows();
    }
    Ok(())
}

/// meta/info.json, refused unless it is LeRobot v3.
fn read_info(info_path: &Path) -> Result<Info, DataError> {
    let text = std::fs::read_to_string(info_path).map_err(DataError::io(info_path))?;
    let info: Info = serde_json::from_str(&text).map_err(|e| DataError::format(info_path, e.to_string()))?;
    if info.codebase_version != CODEBASE_VERSION && info.codebase_version != V21 {
        return Err(DataError::key(
            info_path,
            "codebase_version",
            format!(
                "is {:?}, this reader reads {CODEBASE_VERSION:?} and {V21:?}",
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
    // Video cameras get sized placeholders here, filled from their mp4 files once every data
    // file is read (video_frames).
    let mut camera_images = spec
        .cameras
        .iter()
        .map(|c| match c.storage {
            ImageStorage::Png => pngs::<Image>(column(batch, path, &c.key)?, c.size, rows, &c.key),
            ImageStorage::Video => Ok(vec![
                Image {
                    height: c.size[0],
                    width: c.size[1],
                    rgb: Vec::new(),
                };
                batch.num_rows()
            ]),
        })
        .map(|images| images.map(Vec::into_iter))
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
        let off = f64::from((timestamp - expected_time).abs());
        if off.is_nan() || off > TIMESTAMP_TOLERANCE_S {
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

/// The first index column named by a parquet file's pandas metadata.
fn pandas_index_column(metadata: &arrow_schema::Metadata) -> Option<String> {
    let pandas: serde_json::Value = serde_json::from_str(metadata.get("pandas")?).ok()?;
    pandas["index_columns"][0].as_str().map(str::to_string)
}

/// meta/tasks.parquet (v3.0) or meta/tasks.jsonl (v2.1): the task strings by task_index (empty
/// when neither file is there).
fn read_tasks(root: &Path) -> Result<Vec<String>, DataError> {
    let v21 = root.join("meta/tasks.jsonl");
    if v21.is_file() {
        let mut tasks = Vec::new();
        for (line, object) in jsonl(&v21)?.iter().enumerate() {
            let index = jsonl_integer(&v21, line, object, "task_index")?;
            let task = object["task"].as_str().ok_or_else(|| {
                DataError::key(
                    &v21,
                    "task",
                    format!("line {}: missing or not a string", line + 1),
                )
            })?;
            tasks.push((index, task.to_string()));
        }
        tasks.sort();
        return Ok(tasks.into_iter().map(|(_, t)| t).collect());
    }
    let path = root.join("meta/tasks.parquet");
    if !path.exists() {
        return Ok(Vec::new());
    }
    let file = std::fs::File::open(&path).map_err(DataError::io(&path))?;
    let builder = ParquetRecordBatchReaderBuilder::try_new(file)
        .map_err(|e| DataError::format(&path, e.to_string()))?;
    // The task string is pandas' index: a `task` column (as we write it) or the column the
    // file's pandas metadata names (LeRobot's writer: `__index_level_0__`).
    let task_key = match builder.schema().column_with_name("task") {
        Some(_) => "task".to_string(),
        None => pandas_index_column(builder.schema().metadata()).unwrap_or_else(|| "task".to_string()),
    };
    let reader = builder
        .build()
        .map_err(|e| DataError::format(&path, e.to_string()))?;
    let mut tasks: Vec<(i64, String)> = Vec::new();
    let mut first = 0;
    for batch in reader {
        let batch = batch.map_err(|e| DataError::format(&path, e.to_string()))?;
        let rows = Rows { path: &path, first };
        first += batch.num_rows();
        let index = integers(column(&batch, &path, "task_index")?, rows, "task_index")?;
        let names = column(&batch, &path, &task_key)?;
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
