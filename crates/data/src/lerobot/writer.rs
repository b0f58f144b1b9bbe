//! Writing a LeRobot v3 dataset, atomically: everything goes to a hidden staging folder beside
//! the destination, which is renamed into place by [`LeRobotWriter::finish`]; an interrupted run
//! leaves only `.<name>.partial-<pid>`, never a folder that looks complete.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow_array::builder::{ListBuilder, StringBuilder};
use arrow_array::{
    ArrayRef, BinaryArray, FixedSizeListArray, Float32Array, Int64Array, RecordBatch, StringArray,
    StructArray,
};
use arrow_schema::{DataType, Field, Schema};
use parquet::arrow::ArrowWriter;
use serde_json::json;

use super::schema::{
    ACTION, CODEBASE_VERSION, DATA_PATH, Info, STATE, VIDEO_PATH, data_file, episodes_file, features,
};
use crate::stats::{FeatureStats, ImageStatsAccumulator};
use crate::{DataError, DatasetSpec, Episode, ImageStorage};

/// Data files are closed after about this many bytes of images (LeRobot's 100 MB).
const DATA_FILE_BYTES: usize = 100 << 20;

#[derive(Debug)]
pub struct LeRobotWriter {
    /// The dataset being written, put in place by `finish`.
    staging: sp_io::StagedDir,
    spec: DatasetSpec,
    tasks: Vec<String>,
    /// Frames of the open data file.
    rows: Rows,
    file_index: usize,
    episodes: Vec<EpisodeRow>,
    total_frames: usize,
    states: Vec<f32>,
    actions: Vec<f32>,
    /// One per camera, then one per depth camera.
    image_stats: Vec<ImageStatsAccumulator>,
    #[cfg(feature = "video")]
    videos: super::video_writer::VideoStreams,
}

#[derive(Debug, Default)]
struct Rows {
    /// PNG bytes per camera, then per depth camera.
    images: Vec<Vec<Vec<u8>>>,
    image_bytes: usize,
    state: Vec<f32>,
    action: Vec<f32>,
    timestamp: Vec<f32>,
    frame_index: Vec<i64>,
    episode_index: Vec<i64>,
    index: Vec<i64>,
    task_index: Vec<i64>,
}

#[derive(Debug)]
struct EpisodeRow {
    task: String,
    length: usize,
    from: usize,
    file_index: usize,
    /// One per video camera, in spec order.
    #[cfg(feature = "video")]
    videos: Vec<super::video_writer::VideoPlacement>,
}

fn float_list(values: Vec<f32>, width: usize) -> ArrayRef {
    let item = Arc::new(Field::new("item", DataType::Float32, true));
    Arc::new(
        FixedSizeListArray::try_new(item, width as i32, Arc::new(Float32Array::from(values)), None)
            .unwrap_or_else(|e| unreachable!("rows of equal width: {e}")),
    )
}

fn image_column(pngs: Vec<Vec<u8>>) -> ArrayRef {
    let n = pngs.len();
    let bytes: ArrayRef = Arc::new(BinaryArray::from_iter_values(pngs));
    let path: ArrayRef = Arc::new(StringArray::from(vec![None::<&str>; n]));
    Arc::new(StructArray::from(vec![
        (Arc::new(Field::new("bytes", DataType::Binary, true)), bytes),
        (Arc::new(Field::new("path", DataType::Utf8, true)), path),
    ]))
}

fn write_parquet(
    path: &Path,
    columns: Vec<(String, ArrayRef)>,
    metadata: Option<(String, String)>,
) -> Result<(), DataError> {
    let fields: Vec<Field> = columns
        .iter()
        .map(|(name, a)| Field::new(name, a.data_type().clone(), true))
        .collect();
    let mut schema = Schema::new(fields);
    if let Some((k, v)) = metadata {
        schema = schema.with_metadata(BTreeMap::from([(k, v)]));
    }
    let schema = Arc::new(schema);
    let batch = RecordBatch::try_new(schema.clone(), columns.into_iter().map(|(_, a)| a).collect())
        .map_err(|e| DataError::format(path, e.to_string()))?;
    if let Some(parent) = path.parent() {
        std::fs::create_dir_all(parent).map_err(DataError::io(parent))?;
    }
    let file = std::fs::File::create(path).map_err(DataError::io(path))?;
    let mut writer =
        ArrowWriter::try_new(file, schema, None).map_err(|e| DataError::format(path, e.to_string()))?;
    writer
        .write(&batch)
        .map_err(|e| DataError::format(path, e.to_string()))?;
    writer
        .close()
        .map_err(|e| DataError::format(path, e.to_string()))?;
    Ok(())
}

fn write_json(path: &Path, value: &serde_json::Value) -> Result<(), DataError> {
    let text = serde_json::to_string_pretty(value).map_err(|e| DataError::format(path, e.to_string()))?;
    std::fs::write(path, text).map_err(DataError::io(path))
}

impl LeRobotWriter {
    /// Starts a dataset that will appear at `out` when finished. Refuses an existing `out`.
    pub fn create(out: &Path, spec: DatasetSpec) -> Result<Self, DataError> {
        if out.exists() {
            return Err(DataError::format(
                out,
                "already exists; choose a new folder or remove it",
            ));
        }
        if !cfg!(feature = "video")
            && let Some(c) = spec.cameras.iter().find(|c| c.storage == ImageStorage::Video)
        {
            return Err(DataError::Invalid(format!(
                "camera `{}` is to be stored as video; this build has no video support (build with the `video` feature)",
                c.key
            )));
        }
        let staging = sp_io::StagedDir::new(out)?;
        std::fs::create_dir_all(staging.path().join("meta")).map_err(DataError::io(staging.path()))?;
        let image_stats = (spec.cameras.iter().map(|_| 3))
            .chain(spec.depth_cameras.iter().map(|_| 1))
            .map(ImageStatsAccumulator::new)
            .collect();
        Ok(Self {
            #[cfg(feature = "video")]
            videos: super::video_writer::VideoStreams::new(&spec.cameras, spec.fps),
            staging,
            rows: Rows {
                images: vec![Vec::new(); spec.cameras.len() + spec.depth_cameras.len()],
                ..Rows::default()
            },
            image_stats,
            spec,
            tasks: Vec::new(),
            file_index: 0,
            episodes: Vec::new(),
            total_frames: 0,
            states: Vec::new(),
            actions: Vec::new(),
        })
    }

    /// Checks an episode against the spec: camera and depth counts and sizes, vector widths,
    /// finite values.
    fn check(&self, episode: &Episode) -> Result<(), DataError> {
        let bad = |reason: String| DataError::Invalid(format!("episode {}: {reason}", self.episodes.len()));
        if episode.frames.is_empty() {
            return Err(bad("has no frames".into()));
        }
        for (t, frame) in episode.frames.iter().enumerate() {
            if frame.images.len() != self.spec.cameras.len() {
                return Err(bad(format!(
                    "frame {t} has {} images for {} cameras",
                    frame.images.len(),
                    self.spec.cameras.len()
                )));
            }
            for (image, camera) in frame.images.iter().zip(&self.spec.cameras) {
                if [image.height, image.width] != camera.size
                    || image.rgb.len() != image.height * image.width * 3
                {
                    return Err(bad(format!(
                        "frame {t}: `{}` is {}x{}, expected {:?}",
                        camera.key, image.height, image.width, camera.size
                    )));
                }
            }
            if frame.depths.len() != self.spec.depth_cameras.len() {
                return Err(bad(format!(
                    "frame {t} has {} depth maps for {} depth cameras",
                    frame.depths.len(),
                    self.spec.depth_cameras.len()
                )));
            }
            for (depth, camera) in frame.depths.iter().zip(&self.spec.depth_cameras) {
                if [depth.height, depth.width] != camera.size
                    || depth.millimetres.len() != depth.height * depth.width
                {
                    return Err(bad(format!(
                        "frame {t}: `{}` is {}x{}, expected {:?}",
                        camera.key, depth.height, depth.width, camera.size
                    )));
                }
            }
            for (key, values, names) in [
                (STATE, &frame.state, &self.spec.state_names),
                (ACTION, &frame.action, &self.spec.action_names),
            ] {
                if values.len() != names.len() {
                    return Err(bad(format!(
                        "frame {t}: `{key}` has {} values, expected {}",
                        values.len(),
                        names.len()
                    )));
                }
                if let Some(i) = values.iter().position(|v| !v.is_finite()) {
                    return Err(bad(format!(
                        "frame {t}: `{key}`[{i}] ({}) is {}",
                        names[i], values[i]
                    )));
                }
            }
        }
        Ok(())
    }

    pub fn add_episode(&mut self, episode: &Episode) -> Result<(), DataError> {
        self.check(episode)?;
        let task_index = match self.tasks.iter().position(|t| *t == episode.task) {
            Some(i) => i,
            None => {
                self.tasks.push(episode.task.clone());
                self.tasks.len() - 1
            }
        };
        let episode_index = self.episodes.len();
        let from = self.total_frames;
        #[cfg(feature = "video")]
        let videos = self.videos.push(self.staging.path(), episode)?;
        for (t, frame) in episode.frames.iter().enumerate() {
            for (c, image) in frame.images.iter().enumerate() {
                if self.spec.cameras[c].storage == ImageStorage::Png {
                    let png = image.encode_png();
                    self.rows.image_bytes += png.len();
                    self.rows.images[c].push(png);
                }
                self.image_stats[c].add(image);
            }
            let cameras = self.spec.cameras.len();
            for (d, depth) in frame.depths.iter().enumerate() {
                let png = depth.encode_png();
                self.rows.image_bytes += png.len();
                self.rows.images[cameras + d].push(png);
                self.image_stats[cameras + d].add_depth(depth);
            }
            self.rows.state.extend(&frame.state);
            self.rows.action.extend(&frame.action);
            self.states.extend(&frame.state);
            self.actions.extend(&frame.action);
            self.rows.timestamp.push(frame.timestamp);
            self.rows.frame_index.push(t as i64);
            self.rows.episode_index.push(episode_index as i64);
            self.rows.index.push((from + t) as i64);
            self.rows.task_index.push(task_index as i64);
        }
        self.total_frames += episode.frames.len();
        self.episodes.push(EpisodeRow {
            task: episode.task.clone(),
            length: episode.frames.len(),
            from,
            file_index: self.file_index,
            #[cfg(feature = "video")]
            videos,
        });
        if self.rows.image_bytes >= DATA_FILE_BYTES {
            self.flush()?;
        }
        Ok(())
    }

    /// Writes the open data file.
    fn flush(&mut self) -> Result<(), DataError> {
        if self.rows.index.is_empty() {
            return Ok(());
        }
        let streams = self.spec.cameras.len() + self.spec.depth_cameras.len();
        let rows = std::mem::replace(
            &mut self.rows,
            Rows {
                images: vec![Vec::new(); streams],
                ..Rows::default()
            },
        );
        let mut columns: Vec<(String, ArrayRef)> = self
            .spec
            .cameras
            .iter()
            .chain(&self.spec.depth_cameras)
            .zip(rows.images)
            .filter(|(camera, _)| camera.storage == ImageStorage::Png)
            .map(|(camera, pngs)| (camera.key.clone(), image_column(pngs)))
            .collect();
        columns.push((STATE.into(), float_list(rows.state, self.spec.state_names.len())));
        columns.push((
            ACTION.into(),
            float_list(rows.action, self.spec.action_names.len()),
        ));
        columns.push(("timestamp".into(), Arc::new(Float32Array::from(rows.timestamp))));
        for (name, values) in [
            ("frame_index", rows.frame_index),
            ("episode_index", rows.episode_index),
            ("index", rows.index),
            ("task_index", rows.task_index),
        ] {
            columns.push((name.into(), Arc::new(Int64Array::from(values))));
        }
        write_parquet(
            &self.staging.path().join(data_file(0, self.file_index)),
            columns,
            None,
        )?;
        self.file_index += 1;
        Ok(())
    }

    fn write_tasks(&self) -> Result<(), DataError> {
        // The task string is the pandas index, as LeRobot's loader expects.
        let pandas = json!({
            "index_columns": ["task"],
            "column_indexes": [{"name": null, "field_name": null, "pandas_type": "unicode", "numpy_type": "object", "metadata": {"encoding": "UTF-8"}}],
            "columns": [
                {"name": "task_index", "field_name": "task_index", "pandas_type": "int64", "numpy_type": "int64", "metadata": null},
                {"name": "task", "field_name": "task", "pandas_type": "unicode", "numpy_type": "object", "metadata": null}
            ],
            "creator": {"library": "stereopolicy", "version": env!("CARGO_PKG_VERSION")},
            "pandas_version": "2.2.3"
        });
        let columns: Vec<(String, ArrayRef)> = vec![
            (
                "task_index".into(),
                Arc::new(Int64Array::from_iter_values(0..self.tasks.len() as i64)),
            ),
            (
                "task".into(),
                Arc::new(StringArray::from_iter_values(&self.tasks)),
            ),
        ];
        write_parquet(
            &self.staging.path().join("meta/tasks.parquet"),
            columns,
            Some(("pandas".into(), pandas.to_string())),
        )
    }

    fn write_episodes(&self) -> Result<(), DataError> {
        let mut tasks = ListBuilder::new(StringBuilder::new());
        for e in &self.episodes {
            tasks.values().append_value(&e.task);
            tasks.append(true);
        }
        let ints = |f: &dyn Fn(usize, &EpisodeRow) -> usize| -> ArrayRef {
            Arc::new(Int64Array::from_iter_values(
                self.episodes.iter().enumerate().map(|(i, e)| f(i, e) as i64),
            ))
        };
        #[allow(unused_mut)]
        let mut columns: Vec<(String, ArrayRef)> = vec![
            ("episode_index".into(), ints(&|i, _| i)),
            ("tasks".into(), Arc::new(tasks.finish())),
            ("length".into(), ints(&|_, e| e.length)),
            ("dataset_from_index".into(), ints(&|_, e| e.from)),
            ("dataset_to_index".into(), ints(&|_, e| e.from + e.length)),
            ("data/chunk_index".into(), ints(&|_, _| 0)),
            ("data/file_index".into(), ints(&|_, e| e.file_index)),
            ("meta/episodes/chunk_index".into(), ints(&|_, _| 0)),
            ("meta/episodes/file_index".into(), ints(&|_, _| 0)),
        ];
        #[cfg(feature = "video")]
        for (v, key) in self.videos.keys().enumerate() {
            let seconds = |f: &dyn Fn(&super::video_writer::VideoPlacement) -> f64| -> ArrayRef {
                Arc::new(arrow_array::Float64Array::from_iter_values(
                    self.episodes.iter().map(|e| f(&e.videos[v])),
                ))
            };
            columns.push((format!("videos/{key}/chunk_index"), ints(&|_, _| 0)));
            columns.push((
                format!("videos/{key}/file_index"),
                ints(&|_, e| e.videos[v].file_index),
            ));
            columns.push((format!("videos/{key}/from_timestamp"), seconds(&|p| p.from_s)));
            columns.push((format!("videos/{key}/to_timestamp"), seconds(&|p| p.to_s)));
        }
        write_parquet(&self.staging.path().join(episodes_file(0, 0)), columns, None)
    }

    fn write_stats(&self) -> Result<(), DataError> {
        let mut stats = BTreeMap::new();
        let vectors = |values: &[f32], width: usize| {
            serde_json::to_value(FeatureStats::of_vectors(values.chunks_exact(width.max(1)), width))
        };
        let to_json = |r: Result<serde_json::Value, serde_json::Error>| r.unwrap_or_default();
        stats.insert(
            STATE.to_string(),
            to_json(vectors(&self.states, self.spec.state_names.len())),
        );
        stats.insert(
            ACTION.to_string(),
            to_json(vectors(&self.actions, self.spec.action_names.len())),
        );
        let streams = self.spec.cameras.iter().chain(&self.spec.depth_cameras);
        for (camera, acc) in streams.zip(&self.image_stats) {
            stats.insert(camera.key.clone(), to_json(serde_json::to_value(acc.finish())));
        }
        write_json(
            &self.staging.path().join("meta/stats.json"),
            &serde_json::to_value(stats).unwrap_or_default(),
        )
    }

    /// Writes `bytes` as the file `relative` inside the dataset (e.g. a `meta/` record of how
    /// it was made), placed with the dataset by [`LeRobotWriter::finish`] and never without it.
    pub fn add_file(&mut self, relative: &Path, bytes: &[u8]) -> Result<(), DataError> {
        let path = self.staging.path().join(relative);
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).map_err(DataError::io(dir))?;
        }
        std::fs::write(&path, bytes).map_err(DataError::io(&path))
    }

    /// Writes the metadata and moves the dataset into place. Returns its path.
    pub fn finish(mut self) -> Result<PathBuf, DataError> {
        if self.episodes.is_empty() {
            return Err(DataError::Invalid("no episodes were added".into()));
        }
        self.flush()?;
        #[cfg(feature = "video")]
        self.videos.finish()?;
        self.write_tasks()?;
        self.write_episodes()?;
        self.write_stats()?;
        let info = Info {
            codebase_version: CODEBASE_VERSION.into(),
            robot_type: Some(self.spec.robot_type.clone()),
            total_episodes: self.episodes.len(),
            total_frames: self.total_frames,
            total_tasks: self.tasks.len(),
            chunks_size: 1000,
            data_files_size_in_mb: 100,
            video_files_size_in_mb: 200,
            fps: self.spec.fps,
            splits: [("train".to_string(), format!("0:{}", self.episodes.len()))].into(),
            data_path: DATA_PATH.into(),
            video_path: Some(VIDEO_PATH.into()),
            features: features(&self.spec),
            extra: BTreeMap::new(),
        };
        let info = serde_json::to_value(&info).map_err(|e| DataError::Invalid(e.to_string()))?;
        write_json(&self.staging.path().join("meta/info.json"), &info)?;
        Ok(self.staging.commit_new()?)
    }
}
