//! robomimic HDF5 files (the layout of robomimic 0.3 and of the Diffusion Policy and
//! StereoPolicy simulated benchmarks), read into the same [`Dataset`] as LeRobot folders:
//!
//! ```text
//! data                      attrs: total, env_args (JSON: env_name, env_kwargs.control_freq)
//! data/demo_N/actions       (T, A) float, read as stored
//! data/demo_N/obs/<key>     images (T, H, W, 3) uint8, row 0 at the top; low-dim (T, D)
//! mask/<filter>             demo names (not used: every demo is read, training splits its own)
//! ```
//!
//! - Demos are read in the order of their number (`demo_2` before `demo_10`).
//! - Cameras: robomimic has no stereo notion, so the pairs must be named
//!   ([`StereoMapping`], e.g. `--stereo left=agentview_left_image,right=agentview_right_image`);
//!   images are read as stored: robomimic's `dataset_states_to_obs` stores the observations of
//!   `EnvRobosuite.get_observation`, which already flips robosuite's OpenGL renders upright
//!   (`di[k][::-1]`). Not yet checked against a file robomimic itself wrote (none is reachable
//!   from this machine); LIBERO's files are stored upside down and would need a flip.
//! - State: `robot0_eef_pos` (3), `robot0_eef_quat` (4, xyzw), `robot0_gripper_qpos` (2),
//!   concatenated in that order, as Diffusion Policy's robomimic image tasks use them.
//! - Actions: as stored. robomimic's own datasets hold 7-D delta actions (position, axis-angle,
//!   gripper) in [-1, 1]; the absolute-action files of Diffusion Policy hold 7-D absolute poses,
//!   which DP turns into 10-D (position, 6-D rotation, gripper) at load time. That conversion is
//!   not done here: a policy trained on these files predicts the actions the file holds.
//! - fps: `env_kwargs.control_freq` of `env_args` (robosuite's 20 Hz when absent); the task
//!   string is `env_name`.

use std::path::Path;

use hdf5_metno as hdf5;

use crate::{
    CameraSpec, DataError, Dataset, DatasetFormat, DatasetSpec, Episode, Frame, Image, StereoMapping,
};

/// The low-dim observations concatenated into the state, with their widths.
pub const STATE_KEYS: [(&str, usize); 3] = [
    ("robot0_eef_pos", 3),
    ("robot0_eef_quat", 4),
    ("robot0_gripper_qpos", 2),
];

/// robosuite's control frequency, when a file does not state its own.
const DEFAULT_FPS: u32 = 20;

fn h5(path: &Path, key: &str) -> impl FnOnce(hdf5::Error) -> DataError {
    let (path, key) = (path.to_path_buf(), key.to_string());
    move |e| DataError::key(path, key, e.to_string())
}

/// `data.attrs["env_args"]` as JSON (`{}` when absent).
fn env_args(path: &Path, data: &hdf5::Group) -> Result<serde_json::Value, DataError> {
    let Ok(attr) = data.attr("env_args") else {
        return Ok(serde_json::json!({}));
    };
    let text = attr
        .read_scalar::<hdf5::types::VarLenUnicode>()
        .map(|s| s.as_str().to_string())
        .or_else(|_| {
            attr.read_scalar::<hdf5::types::VarLenAscii>()
                .map(|s| s.as_str().to_string())
        })
        .map_err(h5(path, "data.attrs.env_args"))?;
    serde_json::from_str(&text).map_err(|e| DataError::key(path, "data.attrs.env_args", e.to_string()))
}

/// `demo_N` members of `data`, by N.
fn demo_names(path: &Path, data: &hdf5::Group) -> Result<Vec<String>, DataError> {
    let mut demos: Vec<(u64, String)> = data
        .member_names()
        .map_err(h5(path, "data"))?
        .into_iter()
        .filter_map(|name| Some((name.strip_prefix("demo_")?.parse().ok()?, name)))
        .collect();
    demos.sort();
    if demos.is_empty() {
        return Err(DataError::key(path, "data", "holds no demo_N groups"));
    }
    Ok(demos.into_iter().map(|(_, name)| name).collect())
}

/// A float dataset as rows of `width` (width from the file when `None`), every value finite.
fn float_rows(
    path: &Path,
    group: &hdf5::Group,
    key: &str,
    full_key: &str,
    length: Option<usize>,
) -> Result<(Vec<Vec<f32>>, usize), DataError> {
    let dataset = group.dataset(key).map_err(h5(path, full_key))?;
    let shape = dataset.shape();
    let [rows, width] = match shape[..] {
        [rows, width] => [rows, width],
        [rows] => [rows, 1],
        _ => {
            return Err(DataError::key(
                path,
                full_key,
                format!("has shape {shape:?}, expected (T, D)"),
            ));
        }
    };
    if let Some(length) = length
        && rows != length
    {
        return Err(DataError::key(
            path,
            full_key,
            format!("has {rows} rows, the demo's actions have {length}"),
        ));
    }
    let values: Vec<f64> = dataset.read_raw().map_err(h5(path, full_key))?;
    if let Some(i) = values.iter().position(|v| !v.is_finite()) {
        return Err(DataError::key(
            path,
            full_key,
            format!("row {}, dimension {} is {}", i / width, i % width, values[i]),
        ));
    }
    let rows = values
        .chunks_exact(width)
        .map(|r| r.iter().map(|&v| v as f32).collect())
        .collect();
    Ok((rows, width))
}

/// (T, H, W, 3) uint8 frames of `obs/<key>`, as stored (upright: robomimic's observation
/// extraction already flips robosuite's renders; LIBERO's files are upside down and are not
/// flipped here).
fn images(
    path: &Path,
    obs: &hdf5::Group,
    key: &str,
    full_key: &str,
    length: usize,
) -> Result<Vec<Image>, DataError> {
    let dataset = obs.dataset(key).map_err(h5(path, full_key))?;
    let shape = dataset.shape();
    let [rows, height, width, 3] = shape[..] else {
        return Err(DataError::key(
            path,
            full_key,
            format!("has shape {shape:?}, expected (T, H, W, 3) images"),
        ));
    };
    if rows != length {
        return Err(DataError::key(
            path,
            full_key,
            format!("has {rows} frames, the demo's actions have {length}"),
        ));
    }
    let pixels: Vec<u8> = dataset.read_raw().map_err(h5(path, full_key))?;
    let row_bytes = width * 3;
    Ok(pixels
        .chunks_exact(height * row_bytes)
        .map(|stored| Image {
            width,
            height,
            rgb: stored.to_vec(),
        })
        .collect())
}

/// Image observation keys of a demo (4-D uint8 datasets), for error messages.
fn image_keys(obs: &hdf5::Group) -> Vec<String> {
    obs.member_names()
        .unwrap_or_default()
        .into_iter()
        .filter(|k| obs.dataset(k).is_ok_and(|d| d.shape().len() == 4))
        .collect()
}

/// What a robomimic file holds, without reading its frames.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Summary {
    pub env_args: serde_json::Value,
    /// (name, frames) of every demo, in numeric order.
    pub demos: Vec<(String, usize)>,
    /// Observation keys of the first demo with their shapes (frames first).
    pub observations: Vec<(String, Vec<usize>)>,
    pub action_shape: Vec<usize>,
    /// Demo names of each `mask/<filter>`.
    pub masks: Vec<(String, Vec<String>)>,
}

/// Reads the structure of the robomimic file `path`.
pub fn summary(path: &Path) -> Result<Summary, DataError> {
    let file = hdf5::File::open(path)
        .map_err(|e| DataError::format(path, format!("not a readable HDF5 file: {e}")))?;
    let data = file.group("data").map_err(h5(path, "data"))?;
    let names = demo_names(path, &data)?;
    let shape = |key: &str| -> Result<Vec<usize>, DataError> {
        Ok(file.dataset(key).map_err(h5(path, key))?.shape())
    };
    let demos = names
        .iter()
        .map(|d| Ok((d.clone(), shape(&format!("data/{d}/actions"))?[0])))
        .collect::<Result<_, DataError>>()?;
    let obs = data
        .group(&format!("{}/obs", names[0]))
        .map_err(h5(path, "obs"))?;
    let observations = obs
        .member_names()
        .map_err(h5(path, "obs"))?
        .into_iter()
        .map(|k| Ok((k.clone(), shape(&format!("data/{}/obs/{k}", names[0]))?)))
        .collect::<Result<_, DataError>>()?;
    let masks = match file.group("mask") {
        Ok(group) => group
            .member_names()
            .map_err(h5(path, "mask"))?
            .into_iter()
            .map(|m| {
                let demos: Vec<hdf5::types::FixedAscii<64>> = group
                    .dataset(&m)
                    .and_then(|d| d.read_raw())
                    .map_err(h5(path, &format!("mask/{m}")))?;
                Ok((m, demos.iter().map(|d| d.as_str().to_string()).collect()))
            })
            .collect::<Result<_, DataError>>()?,
        Err(_) => Vec::new(),
    };
    Ok(Summary {
        env_args: env_args(path, &data)?,
        action_shape: shape(&format!("data/{}/actions", names[0]))?,
        demos,
        observations,
        masks,
    })
}

/// Reads the robomimic file `path` with its stereo pairs named by `mapping`.
pub fn read(path: &Path, mapping: &StereoMapping) -> Result<Dataset, DataError> {
    let file = hdf5::File::open(path)
        .map_err(|e| DataError::format(path, format!("not a readable HDF5 file: {e}")))?;
    let data = file.group("data").map_err(h5(path, "data"))?;
    let env = env_args(path, &data)?;
    let task = env["env_name"].as_str().unwrap_or("robomimic").to_string();
    let fps = env["env_kwargs"]["control_freq"]
        .as_f64()
        .map_or(DEFAULT_FPS, |f| f.round() as u32);
    let demos = demo_names(path, &data)?;
    let first_obs = data
        .group(&format!("{}/obs", demos[0]))
        .map_err(h5(path, &format!("data/{}/obs", demos[0])))?;
    if mapping.is_empty() {
        return Err(DataError::format(
            path,
            format!(
                "robomimic files name no stereo pairs: give them, e.g. --stereo left=KEY,right=KEY (image observations: {:?})",
                image_keys(&first_obs)
            ),
        ));
    }
    let camera_keys = mapping.source_keys().map_err(DataError::Invalid)?;
    let mut cameras = Vec::with_capacity(camera_keys.len());
    for key in &camera_keys {
        let full = format!("data/{}/obs/{key}", demos[0]);
        let dataset = first_obs.dataset(key).map_err(|_| {
            DataError::key(
                path,
                &full,
                format!(
                    "no such observation; image observations are {:?}",
                    image_keys(&first_obs)
                ),
            )
        })?;
        let shape = dataset.shape();
        let [_, h, w, 3] = shape[..] else {
            return Err(DataError::key(
                path,
                &full,
                format!("has shape {shape:?}, expected (T, H, W, 3) images"),
            ));
        };
        cameras.push(CameraSpec {
            key: key.clone(),
            size: [h, w],
            calibration: None,
            storage: Default::default(),
        });
    }
    let mut episodes = Vec::with_capacity(demos.len());
    let mut action_width = None;
    for demo in &demos {
        let group = data.group(demo).map_err(h5(path, &format!("data/{demo}")))?;
        let (actions, width) = float_rows(path, &group, "actions", &format!("data/{demo}/actions"), None)?;
        if *action_width.get_or_insert(width) != width {
            return Err(DataError::key(
                path,
                format!("data/{demo}/actions"),
                format!(
                    "is {width}-D, earlier demos' actions are {}-D",
                    action_width.unwrap_or(width)
                ),
            ));
        }
        let length = actions.len();
        let obs = group
            .group("obs")
            .map_err(h5(path, &format!("data/{demo}/obs")))?;
        let mut state: Vec<Vec<f32>> = vec![Vec::new(); length];
        for (key, expected) in STATE_KEYS {
            let full = format!("data/{demo}/obs/{key}");
            let (rows, width) = float_rows(path, &obs, key, &full, Some(length))?;
            if width != expected {
                return Err(DataError::key(
                    path,
                    full,
                    format!("is {width}-D, expected {expected}"),
                ));
            }
            state.iter_mut().zip(rows).for_each(|(s, r)| s.extend(r));
        }
        let mut streams = camera_keys
            .iter()
            .map(|key| images(path, &obs, key, &format!("data/{demo}/obs/{key}"), length).map(Vec::into_iter))
            .collect::<Result<Vec<_>, _>>()?;
        let frames = state
            .into_iter()
            .zip(actions)
            .enumerate()
            .map(|(t, (state, action))| Frame {
                images: streams.iter_mut().filter_map(Iterator::next).collect(),
                depths: Vec::new(),
                state,
                action,
                timestamp: t as f32 / fps.max(1) as f32,
            })
            .collect();
        episodes.push(Episode {
            task: task.clone(),
            frames,
        });
    }
    let names = |prefix: &str, n: usize| (0..n).map(|i| format!("{prefix}_{i}")).collect::<Vec<_>>();
    let state_names = STATE_KEYS
        .iter()
        .flat_map(|(key, width)| names(key, *width))
        .collect();
    mapping.apply(&mut cameras, &mut episodes)?;
    Ok(Dataset {
        root: path.to_path_buf(),
        format: DatasetFormat::Robomimic,
        spec: DatasetSpec {
            fps,
            robot_type: env["env_kwargs"]["robots"][0]
                .as_str()
                .unwrap_or_default()
                .to_string(),
            cameras,
            depth_cameras: Vec::new(),
            state_names,
            action_names: names("action", action_width.unwrap_or(0)),
        },
        episodes,
    })
}
