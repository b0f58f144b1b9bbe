//! Training windows from a recorded dataset: observation frames 0..To of each T-window (camera
//! views as stereo pairs, proprio) and the window's T actions.

use burn::prelude::*;
use sp_data::lerobot::Side;
use sp_data::lerobot::keys::image_key;
use sp_data::sampler::SequenceSampler;
use sp_data::{Episode, LeRobotDataset};
use sp_policy::observation::push_chw;
use sp_policy::{LinearNormalizer, ObsBatch, PolicyError, ViewFrames};

use crate::BatchSource;

/// Dimensions 3..9 of the pose layout hold the rotation 6D, already in [-1, 1]: not rescaled.
pub const ROTATION_DIMS: [usize; 6] = [3, 4, 5, 6, 7, 8];

/// Windows over a subset of a dataset's episodes.
#[derive(Debug)]
pub struct DatasetSource<'a> {
    episodes: Vec<&'a Episode>,
    sampler: SequenceSampler,
    /// Per view, the image indices (within a frame) of its left and right camera.
    views: Vec<(usize, Option<usize>)>,
    obs_steps: usize,
    size: [usize; 2],
}

impl<'a> DatasetSource<'a> {
    /// `views`: view names whose `<view>_left` / `<view>_right` images the dataset read (in the
    /// order of `dataset.spec.cameras`); a view without a right camera is monocular.
    pub fn new(
        dataset: &'a LeRobotDataset,
        episodes: &[usize],
        views: &[String],
        horizon: usize,
        obs_steps: usize,
        action_steps: usize,
    ) -> Result<Self, PolicyError> {
        let keys: Vec<&str> = dataset.spec.cameras.iter().map(|c| c.key.as_str()).collect();
        let find = |key: &str| keys.iter().position(|k| *k == key);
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
            views,
            obs_steps,
            size,
        })
    }

    /// Min-max normalizers of state and action over these episodes (rotation dims kept).
    pub fn normalizers(&self) -> Result<(LinearNormalizer, LinearNormalizer), PolicyError> {
        let frames = self.episodes.iter().flat_map(|e| &e.frames);
        let states: Vec<f32> = frames.clone().flat_map(|f| f.state.iter().copied()).collect();
        let actions: Vec<f32> = frames.clone().flat_map(|f| f.action.iter().copied()).collect();
        let first = self.episodes.first().and_then(|e| e.frames.first());
        let (ds, da) = first.map_or((0, 0), |f| (f.state.len(), f.action.len()));
        let keep = |d: usize| {
            if d == 10 {
                ROTATION_DIMS.to_vec()
            } else {
                Vec::new()
            }
        };
        Ok((
            LinearNormalizer::fit("observation.state", &states, ds, &keep(ds))?,
            LinearNormalizer::fit("action", &actions, da, &keep(da))?,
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
                }
            }
        }
        let image = |v: Vec<f32>| Tensor::<5>::from_data(TensorData::new(v, [b, to, 3, h, w]), device);
        let views = lefts
            .into_iter()
            .zip(rights)
            .map(|(l, r)| ViewFrames {
                left: image(l),
                right: (!r.is_empty()).then(|| image(r)),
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
