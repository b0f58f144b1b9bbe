//! Training windows from a recorded dataset: observation frames 0..To of each T-window (camera
//! views as stereo pairs, proprio) and the window's T actions.

use burn::prelude::*;
use sp_data::lerobot::Side;
use sp_data::lerobot::keys::{depth_key, image_key};
use sp_data::sampler::SequenceSampler;
use sp_data::{Dataset, Episode};
use sp_policy::observation::push_chw;
use sp_policy::{LinearNormalizer, ObsBatch, PolicyError, ViewFrames};

use crate::BatchSource;

/// The dimensions of a vector feature that are rotation-matrix entries, by the names the
/// dataset stores (`ee_r11` ... `ee_r23`: a name ending in `r<row><col>`): they already lie in
/// [-1, 1] and are not rescaled. Never decided from the width alone.
pub fn rotation_dims(names: &[String]) -> Vec<usize> {
    let is_entry = |name: &str| {
        let last = name.rsplit(['_', '.']).next().unwrap_or(name);
        let b = last.as_bytes();
        b.len() == 3 && b[0] == b'r' && (b'1'..=b'3').contains(&b[1]) && (b'1'..=b'3').contains(&b[2])
    };
    names
        .iter()
        .enumerate()
        .filter(|(_, n)| is_entry(n))
        .map(|(i, _)| i)
        .collect()
}

/// Windows over a subset of a dataset's episodes.
#[derive(Debug)]
pub struct DatasetSource<'a> {
    episodes: Vec<&'a Episode>,
    /// Names of the state and action dimensions.
    names: (&'a [String], &'a [String]),
    sampler: SequenceSampler,
    /// Per view, the image indices (within a frame) of its left and right camera.
    views: Vec<(usize, Option<usize>)>,
    /// Per view, the index (within a frame's depths) of its left camera's depth, when the
    /// encoder reads depth.
    depths: Option<Vec<usize>>,
    obs_steps: usize,
    size: [usize; 2],
}

impl<'a> DatasetSource<'a> {
    /// `views`: view names whose `<view>_left` / `<view>_right` images the dataset read (in the
    /// order of `dataset.spec.cameras`); a view without a right camera is monocular. With
    /// `depth`, each view's `observation.depth.<view>_left` is read too (refused when absent).
    pub fn new(
        dataset: &'a Dataset,
        episodes: &[usize],
        views: &[String],
        depth: bool,
        [horizon, obs_steps, action_steps]: [usize; 3],
    ) -> Result<Self, PolicyError> {
        let keys: Vec<&str> = dataset.spec.cameras.iter().map(|c| c.key.as_str()).collect();
        let find = |key: &str| keys.iter().position(|k| *k == key);
        let depth_keys: Vec<&str> = dataset
            .spec
            .depth_cameras
            .iter()
            .map(|c| c.key.as_str())
            .collect();
        let depths =
            depth
                .then(|| {
                    views
                        .iter()
                        .map(|v| {
                            let key = depth_key(v);
                            depth_keys.iter().position(|k| *k == key).ok_or_else(|| PolicyError::Data {
                            field: key,
                            reason: format!(
                                "depth missing from {} (has {depth_keys:?}); the encoder reads depth: \
                                 record with `collect --depth`",
                                dataset.root.display()
                            ),
                        })
                        })
                        .collect::<Result<Vec<_>, _>>()
                })
                .transpose()?;
        let views = views
            .iter()
            .map(|v| {
                let (l, r) = (image_key(v, Side::Left), image_key(v, Side::Right));
                let left = find(&l).ok_or_else(|| PolicyError::Data {
                    field: l.clone(),
                    reason: format!("camera missing from {} (has {keys:?})", dataset.root.display()),
                })?;
                Ok((left, find(&r)))
            })
            .collect::<Result<Vec<_>, PolicyError>>()?;
        let size = dataset.spec.cameras.first().map_or([0, 0], |c| c.size);
        if let Some(c) = dataset.spec.cameras.iter().find(|c| c.size != size) {
            return Err(PolicyError::Data {
                field: c.key.clone(),
                reason: format!(
                    "is {:?}, the other cameras {size:?}: one image size per dataset",
                    c.size
                ),
            });
        }
        let episodes: Vec<&Episode> = episodes.iter().map(|&e| &dataset.episodes[e]).collect();
        let lengths: Vec<usize> = episodes.iter().map(|e| e.frames.len()).collect();
        Ok(Self {
            sampler: SequenceSampler::new(
                &lengths,
                horizon,
                obs_steps.saturating_sub(1),
                action_steps.saturating_sub(1),
            ),
            episodes,
            names: (&dataset.spec.state_names, &dataset.spec.action_names),
            views,
            depths,
            obs_steps,
            size,
        })
    }

    /// Min-max normalizers of state and action over these episodes; rotation entries (by
    /// name, [`rotation_dims`]) are kept as they are.
    pub fn normalizers(&self) -> Result<(LinearNormalizer, LinearNormalizer), PolicyError> {
        let frames = self.episodes.iter().flat_map(|e| &e.frames);
        let states: Vec<f32> = frames.clone().flat_map(|f| f.state.iter().copied()).collect();
        let actions: Vec<f32> = frames.clone().flat_map(|f| f.action.iter().copied()).collect();
        let (state_names, action_names) = self.names;
        let (ds, da) = (state_names.len(), action_names.len());
        Ok((
            LinearNormalizer::fit("observation.state", &states, ds, &rotation_dims(state_names))?,
            LinearNormalizer::fit("action", &actions, da, &rotation_dims(action_names))?,
        ))
    }
}

impl BatchSource for DatasetSource<'_> {
    fn len(&self) -> usize {
        self.sampler.len()
    }

    fn batch(&self, indices: &[usize], device: &Device) -> (ObsBatch, Tensor<3>) {
        let b = indices.len();
        let to = self.obs_steps;
        let [h, w] = self.size;
        let mut lefts = vec![Vec::with_capacity(b * to * 3 * h * w); self.views.len()];
        let mut rights = vec![Vec::with_capacity(b * to * 3 * h * w); self.views.len()];
        let mut depths = vec![Vec::<f32>::new(); self.views.len()];
        let (mut state, mut action) = (Vec::<f32>::new(), Vec::<f32>::new());
        let (mut ds, mut da, mut t) = (0, 0, 0);
        for &i in indices {
            let window = self.sampler.window(i);
            let episode = self.episodes[window.episode];
            t = window.frames.len();
            for (step, &f) in window.frames.iter().enumerate() {
                let frame = &episode.frames[f];
                (ds, da) = (frame.state.len(), frame.action.len());
                action.extend(&frame.action);
                if step < to {
                    state.extend(&frame.state);
                    for (v, &(l, r)) in self.views.iter().enumerate() {
                        push_chw(&frame.images[l].rgb, self.size, &mut lefts[v]);
                        if let Some(r) = r {
                            push_chw(&frame.images[r].rgb, self.size, &mut rights[v]);
                        }
                    }
                    for (v, &d) in self.depths.iter().flatten().enumerate() {
                        let metres = frame.depths[d].metres().map(|m| m.unwrap_or(0.0) as f32);
                        depths[v].extend(metres);
                    }
                }
            }
        }
        let image = |v: Vec<f32>| Tensor::<5>::from_data(TensorData::new(v, [b, to, 3, h, w]), device);
        let views = lefts
            .into_iter()
            .zip(rights)
            .zip(depths)
            .map(|((l, r), d)| ViewFrames {
                left: image(l),
                right: (!r.is_empty()).then(|| image(r)),
                depth: self
                    .depths
                    .is_some()
                    .then(|| Tensor::<4>::from_data(TensorData::new(d, [b, to, h, w]), device)),
            })
            .collect();
        (
            ObsBatch {
                views,
                state: Tensor::from_data(TensorData::new(state, [b, to, ds]), device),
            },
            Tensor::from_data(TensorData::new(action, [b, t, da]), device),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::rotation_dims;

    #[test]
    fn rotation_entries_are_found_by_name_not_by_width() {
        let names = |list: &[&str]| list.iter().map(|s| s.to_string()).collect::<Vec<_>>();
        let pose = names(&[
            "ee_x",
            "ee_y",
            "ee_z",
            "ee_r11",
            "ee_r12",
            "ee_r13",
            "ee_r21",
            "ee_r22",
            "ee_r23",
            "ee_gripper",
        ]);
        assert_eq!(rotation_dims(&pose), [3, 4, 5, 6, 7, 8]);
        // Ten dimensions that are not a pose keep every one rescaled.
        let joints = names(&["j0", "j1", "j2", "j3", "j4", "j5", "j6", "j7", "j8", "j9"]);
        assert!(rotation_dims(&joints).is_empty());
        assert!(rotation_dims(&names(&["r1", "rx4", "arm_r34"])).is_empty());
    }
}
