//! From an openpi-style observation message to the policy's inputs.
//!
//! Keys are matched after flattening nested maps (`{"observation": {"state": x}}` is
//! `observation.state`) and reading `/` as `.` (`observation/state` is `observation.state`).
//! For a policy view named `V`:
//! - `observation.images.V_left` and `observation.images.V_right`: the two images of the pair
//!   (monocular policies read `_left` only, or `observation.images.V`);
//! - or `observation.images.V`: one side-by-side frame (H, 2W, 3), split at half width, the left
//!   eye on the left.
//!
//! A view named by a whole key (one with a `.`, such as `observation.image` or
//! `observation.images.top`: how imported LeRobot policies name their cameras) is read from that
//! key: the monocular frame, or a side-by-side pair.
//!
//! Images are uint8 (H, W, 3) or (3, H, W), resized bilinearly when they differ from the
//! training size. `observation.state` is a float or integer vector of Ds values.
//!
//! Depth (policies whose encoder reads it: RGB-D, point clouds): `observation.depth.V_left`, the
//! left camera's z-depth as floats in metres (0 for no return), (H, W) or stacked (T, H, W), at
//! the training size (depth is not resized: interpolating across an edge invents surfaces).
//!
//! History: the policy sees the last To frames. A message with one frame appends it to the
//! connection's history (send one per control step, or the history skips steps). A message may
//! instead carry the whole history stacked, images (T, H, W, 3) and state (T, Ds), oldest first:
//! it replaces the connection's history, which suits clients that ask once per action chunk.
//!
//! Optional:
//! `seed` (integer) fixes the sampling noise of this request; `reset: true` (and nothing else)
//! starts a new episode, clearing the observation history.

use rmpv::Value;
use sp_data::lerobot::Side;
use sp_data::lerobot::keys::{self, camera_key, depth_key, image_key};
use sp_policy::{Sides, StepInputs, ViewImages};

use crate::WireError;
use crate::image::{chw_to_hwc, resize_rgb, split_side_by_side};
use crate::ndarray::{Dtype, NdArray};

/// The key of the proprioceptive state.
pub const STATE_KEY: &str = keys::STATE;

/// The most frames a stacked history may carry; checked before any frame is decoded or resized
/// (the policy reads the last To, 2 in every preset).
pub const MAX_FRAMES: usize = 64;
/// How deep observation maps may nest (`observation/images/front_left` is 3).
pub const MAX_KEY_DEPTH: usize = 8;
/// The longest flattened key accepted, in bytes.
pub const MAX_KEY_BYTES: usize = 256;

/// What the policy needs from each message.
#[derive(Debug, Clone, PartialEq)]
pub struct ObservationMapping {
    /// Policy views by name, in the policy's order.
    pub cameras: Vec<String>,
    /// (H, W) of the training images.
    pub image_size: [usize; 2],
    /// Whether each view needs its right image.
    pub stereo: bool,
    /// Whether each view needs its left camera's depth.
    pub depth: bool,
    /// Ds.
    pub state_dim: usize,
    /// The dataset cameras each view was trained on (a checkpoint's `[stereo]` mapping; empty:
    /// the dataset's own pairs), told to clients so that a simulator renders what the policy saw.
    pub training_cameras: sp_data::StereoMapping,
}

/// One decoded client message.
#[derive(Debug, Clone, PartialEq)]
pub enum Request {
    /// Start a new episode.
    Reset,
    /// Act on this observation. One frame is appended to the connection's history; a stacked
    /// history (T frames, oldest first) replaces it.
    Infer {
        steps: Vec<StepInputs>,
        seed: Option<u64>,
    },
}

fn leaf<'a>(leaves: &'a [(String, Value)], key: &str) -> Option<&'a Value> {
    leaves.iter().find(|(k, _)| k == key).map(|(_, v)| v)
}

/// `(flattened key, value)` of every leaf; encoded arrays are leaves. Nesting deeper than
/// [`MAX_KEY_DEPTH`] or keys longer than [`MAX_KEY_BYTES`] are refused.
fn flatten(value: &Value, prefix: &str, out: &mut Vec<(String, Value)>) -> Result<(), WireError> {
    flatten_at(value, prefix, 0, out)
}

fn flatten_at(
    value: &Value,
    prefix: &str,
    depth: usize,
    out: &mut Vec<(String, Value)>,
) -> Result<(), WireError> {
    let Value::Map(entries) = value else {
        out.push((prefix.to_string(), value.clone()));
        return Ok(());
    };
    if depth >= MAX_KEY_DEPTH {
        let start: String = prefix.chars().take(60).collect();
        return Err(WireError::Message(format!(
            "maps nest deeper than {MAX_KEY_DEPTH} levels under `{start}...`"
        )));
    }
    if !prefix.is_empty() && NdArray::from_value(value, prefix)?.is_some() {
        out.push((prefix.to_string(), value.clone()));
        return Ok(());
    }
    for (k, v) in entries {
        let k = match k {
            Value::String(s) => s.as_str().map(str::to_string),
            Value::Binary(b) => String::from_utf8(b.clone()).ok(),
            _ => None,
        }
        .ok_or_else(|| WireError::Message(format!("a key under `{prefix}` is not a string: {k}")))?
        .replace('/', ".");
        let key = if prefix.is_empty() {
            k
        } else {
            format!("{prefix}.{k}")
        };
        if key.len() > MAX_KEY_BYTES {
            let start: String = key.chars().take(60).collect();
            return Err(WireError::Message(format!(
                "key `{start}...` is {} bytes long; keys are at most {MAX_KEY_BYTES}",
                key.len()
            )));
        }
        flatten_at(v, &key, depth + 1, out)?;
    }
    Ok(())
}

/// The key of a monocular or side-by-side frame of `camera`: `observation.images.<camera>`, or
/// `camera` itself when it is a whole key.
fn frame_key(camera: &str) -> String {
    if camera.contains('.') {
        camera.to_string()
    } else {
        camera_key(camera)
    }
}

/// The key of the documented message's (left) image of `camera`: `observation.images.<camera>_left`,
/// or the whole key a camera is named by.
fn first_image_key(camera: &str) -> String {
    if camera.contains('.') {
        frame_key(camera)
    } else {
        image_key(camera, Side::Left)
    }
}

impl ObservationMapping {
    /// The request keys a client sends for this policy (the documented pair form; a view named
    /// by a whole key is sent under that key).
    pub fn expected_keys(&self) -> Vec<String> {
        let mut keys = Vec::new();
        for camera in &self.cameras {
            keys.push(first_image_key(camera));
            if self.stereo && !camera.contains('.') {
                keys.push(image_key(camera, Side::Right));
            }
            if self.depth {
                keys.push(depth_key(camera));
            }
        }
        keys.push(STATE_KEY.to_string());
        keys
    }

    /// Decodes one message (a msgpack map) into a request, naming the key of any problem.
    pub fn parse(&self, message: &Value) -> Result<Request, WireError> {
        if !matches!(message, Value::Map(_)) {
            return Err(WireError::Message(format!(
                "a message must be a msgpack map of observations, got {}",
                kind(message)
            )));
        }
        let mut leaves = Vec::new();
        flatten(message, "", &mut leaves)?;
        let get = |key: &str| leaf(&leaves, key);
        if get("reset").and_then(Value::as_bool) == Some(true) {
            return Ok(Request::Reset);
        }
        let seed = match get("seed") {
            None | Some(Value::Nil) => None,
            Some(v) => Some(v.as_u64().ok_or_else(|| WireError::Key {
                key: "seed".into(),
                reason: format!("must be a non-negative integer, got {v}"),
            })?),
        };
        let views = self
            .cameras
            .iter()
            .map(|camera| self.view(camera, &leaves))
            .collect::<Result<Vec<_>, _>>()?;
        let states = self.state(get(STATE_KEY))?;
        // Every key must carry the same number of frames.
        let frames = states.len();
        for (camera, view) in self.cameras.iter().zip(&views) {
            if view.len() != frames {
                return Err(WireError::Key {
                    key: frame_key(camera),
                    reason: format!(
                        "has {} frames but `{STATE_KEY}` has {frames}; stacked histories need one state per frame",
                        view.len()
                    ),
                });
            }
        }
        let steps = states
            .into_iter()
            .enumerate()
            .map(|(t, state)| StepInputs {
                views: views.iter().map(|v| v[t].clone()).collect(),
                state,
            })
            .collect();
        Ok(Request::Infer { steps, seed })
    }

    /// The frames of one camera view (one, or a stacked history), with its depth when the
    /// policy reads depth.
    fn view(&self, camera: &str, leaves: &[(String, Value)]) -> Result<Vec<ViewImages>, WireError> {
        let mut frames = self.view_images(camera, leaves)?;
        if self.depth {
            let key = depth_key(camera);
            let value = leaf(leaves, &key).ok_or_else(|| WireError::Key {
                key: key.clone(),
                reason: "is missing: the policy reads depth (float metres, (H, W) or (T, H, W))".into(),
            })?;
            let depths = self.depth_frames(&key, value)?;
            if depths.len() != frames.len() {
                return Err(WireError::Key {
                    key,
                    reason: format!("has {} frames; the images have {}", depths.len(), frames.len()),
                });
            }
            for (frame, depth) in frames.iter_mut().zip(depths) {
                frame.depth = Some(depth);
            }
        }
        Ok(frames)
    }

    /// Depth frames of `key`: float metres, (H, W) or (T, H, W) at the training size.
    fn depth_frames(&self, key: &str, value: &Value) -> Result<Vec<Vec<f32>>, WireError> {
        let bad = |reason: String| WireError::Key {
            key: key.into(),
            reason,
        };
        let array = NdArray::from_value(value, key)?
            .ok_or_else(|| bad("is not an array; send float metres, (H, W) or (T, H, W)".into()))?;
        let [h, w] = self.image_size;
        let frames = match array.shape[..] {
            [ah, aw] if [ah, aw] == [h, w] => 1,
            [t, ah, aw] if [ah, aw] == [h, w] && t <= MAX_FRAMES => t,
            _ => {
                return Err(bad(format!(
                    "has shape {:?}; send ({h}, {w}) or (T, {h}, {w}) with T at most {MAX_FRAMES} (depth is not resized)",
                    array.shape
                )));
            }
        };
        if !matches!(array.dtype, Dtype::F32 | Dtype::F64) {
            return Err(bad(format!(
                "has dtype {}; send float metres (millimetre integers: divide by 1000)",
                array.dtype.numpy_str()
            )));
        }
        let values = array.to_f32().unwrap_or_default();
        if let Some(v) = values.iter().find(|v| !v.is_finite() || **v < 0.0) {
            return Err(bad(format!(
                "holds {v}; depths are finite metres, 0 for no return"
            )));
        }
        Ok(values.chunks(h * w).take(frames).map(<[f32]>::to_vec).collect())
    }

    /// The colour images of one camera view (one, or a stacked history).
    fn view_images(&self, camera: &str, leaves: &[(String, Value)]) -> Result<Vec<ViewImages>, WireError> {
        let get = |key: &str| leaf(leaves, key);
        let (left_key, right_key, pair_key) = (
            image_key(camera, Side::Left),
            image_key(camera, Side::Right),
            frame_key(camera),
        );
        let whole_key = camera.contains('.');
        if !whole_key && let Some(left) = get(&left_key) {
            let left = self.frames(&left_key, left)?;
            let right = match (self.stereo, get(&right_key)) {
                (true, Some(right)) => self.frames(&right_key, right)?.into_iter().map(Some).collect(),
                (true, None) => {
                    return Err(WireError::Key {
                        key: right_key,
                        reason: format!("is missing: the policy is stereo and `{left_key}` came without it"),
                    });
                }
                (false, _) => vec![None; left.len()],
            };
            if right.len() != left.len() {
                return Err(WireError::Key {
                    key: right_key,
                    reason: format!("has {} frames; `{left_key}` has {}", right.len(), left.len()),
                });
            }
            return Ok(left
                .into_iter()
                .zip(right)
                .map(|(left, right)| ViewImages {
                    left,
                    right,
                    depth: None,
                })
                .collect());
        }
        let Some(pair) = get(&pair_key) else {
            if whole_key {
                return Err(WireError::Key {
                    key: pair_key,
                    reason: "is missing (send the camera's uint8 image, (H, W, 3) or (3, H, W))".into(),
                });
            }
            return Err(WireError::Key {
                key: left_key.clone(),
                reason: format!(
                    "is missing (camera `{camera}`; send `{left_key}`{} or a side-by-side `{pair_key}`)",
                    if self.stereo {
                        format!(" and `{right_key}`")
                    } else {
                        String::new()
                    }
                ),
            });
        };
        if !self.stereo {
            return Ok(self
                .frames(&pair_key, pair)?
                .into_iter()
                .map(|left| ViewImages {
                    left,
                    right: None,
                    depth: None,
                })
                .collect());
        }
        let (frames, [h, w]) = hwc_frames(&pair_key, pair)?;
        if w % 2 != 0 {
            return Err(WireError::Key {
                key: pair_key,
                reason: format!("is a side-by-side stereo frame of odd width {w}"),
            });
        }
        Ok(frames
            .iter()
            .map(|pixels| {
                let (left, right) = split_side_by_side(pixels, [h, w]);
                ViewImages {
                    left: resize_rgb(&left, [h, w / 2], self.image_size),
                    right: Some(resize_rgb(&right, [h, w / 2], self.image_size)),
                    depth: None,
                }
            })
            .collect())
    }

    /// The frames of an image key, at the training size.
    fn frames(&self, key: &str, value: &Value) -> Result<Vec<Vec<u8>>, WireError> {
        let (frames, size) = hwc_frames(key, value)?;
        Ok(frames
            .iter()
            .map(|f| resize_rgb(f, size, self.image_size))
            .collect())
    }

    /// The state of each frame: (Ds) for one, (T, Ds) for a stacked history.
    fn state(&self, value: Option<&Value>) -> Result<Vec<Vec<f32>>, WireError> {
        let bad = |reason: String| WireError::Key {
            key: STATE_KEY.into(),
            reason,
        };
        let value =
            value.ok_or_else(|| bad(format!("is missing (a vector of {} values)", self.state_dim)))?;
        let (values, frames) = match NdArray::from_value(value, STATE_KEY)? {
            Some(array) => {
                let frames = match array.shape[..] {
                    [_] => 1,
                    [t, _] => t,
                    _ => return Err(bad(format!("has shape {:?}; send (Ds) or (T, Ds)", array.shape))),
                };
                let values = array
                    .to_f32()
                    .ok_or_else(|| bad(format!("has dtype {}; send floats", array.dtype.numpy_str())))?;
                (values, frames)
            }
            None => match value {
                Value::Array(items) => (
                    items
                        .iter()
                        .map(|v| v.as_f64().map(|x| x as f32))
                        .collect::<Option<Vec<f32>>>()
                        .ok_or_else(|| bad("is a list with non-numbers".into()))?,
                    1,
                ),
                other => return Err(bad(format!("must be an array, got {}", kind(other)))),
            },
        };
        if frames == 0 || values.len() != frames * self.state_dim {
            return Err(bad(format!(
                "has {} values; the policy expects {} per frame",
                values.len(),
                self.state_dim
            )));
        }
        if let Some(i) = values.iter().position(|v| !v.is_finite()) {
            return Err(bad(format!("value {i} is not finite ({})", values[i])));
        }
        Ok(values.chunks(self.state_dim).map(<[f32]>::to_vec).collect())
    }
}

/// The frames of a uint8 image value as interleaved (H, W, 3) pixels, and their size. Accepts
/// (H, W, 3) and (3, H, W) for one frame, (T, H, W, 3) and (T, 3, H, W) for a stacked history.
fn hwc_frames(key: &str, value: &Value) -> Result<(Vec<Vec<u8>>, [usize; 2]), WireError> {
    let bad = |reason: String| WireError::Key {
        key: key.to_string(),
        reason,
    };
    let array = NdArray::from_value(value, key)?
        .ok_or_else(|| bad(format!("must be a msgpack-numpy array, got {}", kind(value))))?;
    if array.dtype != Dtype::U8 {
        return Err(bad(format!(
            "has dtype {}; images must be uint8 (|u1)",
            array.dtype.numpy_str()
        )));
    }
    let (frames, rest) = match array.shape[..] {
        [t, a, b, c] => (t, [a, b, c]),
        [a, b, c] => (1, [a, b, c]),
        _ => (0, [0; 3]),
    };
    let (size, planar) = match rest {
        [h, w, 3] if h > 0 && w > 0 => ([h, w], false),
        [3, h, w] if h > 0 && w > 0 => ([h, w], true),
        _ => {
            return Err(bad(format!(
                "has shape {:?}; images must be (H, W, 3) or (3, H, W), optionally stacked (T, ...)",
                array.shape
            )));
        }
    };
    if frames == 0 {
        return Err(bad("has no frames".into()));
    }
    if frames > MAX_FRAMES {
        return Err(bad(format!(
            "stacks {frames} frames; a history carries at most {MAX_FRAMES} (the policy reads the last To)"
        )));
    }
    let frame_len = size[0] * size[1] * 3;
    let frames = array
        .data
        .chunks_exact(frame_len)
        .map(|f| if planar { chw_to_hwc(f, size) } else { f.to_vec() })
        .collect();
    Ok((frames, size))
}

fn kind(value: &Value) -> &'static str {
    match value {
        Value::Nil => "nil",
        Value::Boolean(_) => "a boolean",
        Value::Integer(_) => "an integer",
        Value::F32(_) | Value::F64(_) => "a float",
        Value::String(_) => "a string",
        Value::Binary(_) => "binary",
        Value::Array(_) => "an array",
        Value::Map(_) => "a map",
        Value::Ext(..) => "an extension",
    }
}

impl ObservationMapping {
    /// The mapping for `policy` with its views named `cameras` (in the policy's view order).
    pub fn for_policy(policy: &sp_policy::DiffusionPolicy, cameras: &[String]) -> Result<Self, WireError> {
        let config = policy.config();
        let (views, image_size) = config
            .encoder
            .images()
            .map_or((0, [0, 0]), |i| (i.views, i.image_size));
        if cameras.len() < views {
            return Err(WireError::Message(format!(
                "the policy reads {views} camera views; {} camera names were given ({cameras:?})",
                cameras.len()
            )));
        }
        let stereo = config.encoder.sides() == Sides::Pair;
        if let Some(whole) = cameras[..views].iter().find(|c| stereo && c.contains('.')) {
            return Err(WireError::Message(format!(
                "camera `{whole}` is a whole key; a stereo policy's views are named (`front` reads `observation.images.front_left` / `_right`)"
            )));
        }
        Ok(Self {
            cameras: cameras[..views].to_vec(),
            image_size,
            stereo,
            depth: config.encoder.reads_depth(),
            state_dim: config.state_dim,
            training_cameras: Default::default(),
        })
    }

    /// The documented message (pair keys, `observation.state`, optional seed) for one frame or,
    /// with several, a stacked history (T, H, W, 3) / (T, Ds): what a client of this policy sends.
    pub fn message(&self, steps: &[StepInputs], seed: Option<u64>) -> Value {
        let [h, w] = self.image_size;
        let stacked = steps.len() != 1;
        let lead = |dims: &[usize]| -> Vec<usize> {
            if stacked {
                [&[steps.len()], dims].concat()
            } else {
                dims.to_vec()
            }
        };
        let images = |pick: &dyn Fn(&StepInputs) -> &[u8]| {
            let pixels = steps.iter().flat_map(|s| pick(s).iter().copied()).collect();
            NdArray::from_u8(lead(&[h, w, 3]), pixels).to_value()
        };
        let mut map = Vec::new();
        for (i, camera) in self.cameras.iter().enumerate() {
            map.push((
                Value::from(first_image_key(camera)),
                images(&|s: &StepInputs| &s.views[i].left),
            ));
            if self.stereo && !camera.contains('.') {
                map.push((
                    Value::from(image_key(camera, Side::Right)),
                    images(&|s: &StepInputs| s.views[i].right.as_deref().unwrap_or_default()),
                ));
            }
            if self.depth {
                let depth: Vec<f32> = steps
                    .iter()
                    .flat_map(|s| s.views[i].depth.iter().flatten().copied())
                    .collect();
                map.push((
                    Value::from(depth_key(camera)),
                    NdArray::from_f32(lead(&[h, w]), &depth).to_value(),
                ));
            }
        }
        let state: Vec<f32> = steps.iter().flat_map(|s| s.state.iter().copied()).collect();
        map.push((
            Value::from(STATE_KEY),
            NdArray::from_f32(lead(&[self.state_dim]), &state).to_value(),
        ));
        if let Some(seed) = seed {
            map.push((Value::from("seed"), Value::from(seed)));
        }
        Value::Map(map)
    }
}
