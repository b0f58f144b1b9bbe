//! The observation history a policy is conditioned on: the last To control steps of one episode,
//! as a rig and a robot deliver them (u8 images, float proprio). The simulator's evaluator and the
//! policy server both keep one per episode (per connection), so both feed the policy alike.
//!
//! The history also keeps the encoder's features of its frames between requests
//! ([`crate::DiffusionPolicy::act`] fills them): a client that asks at every control step (Ta = 1,
//! receding horizon) has one new frame per request, and only it is encoded, where the reference
//! code re-encodes the whole history. With action chunks of Ta >= To every frame of the history is
//! new at each request: only the padded copies of an episode's first frame are saved.

use std::collections::VecDeque;

use burn::prelude::*;

use crate::observation::push_chw;
use crate::{ObsBatch, ViewFrames};

/// One camera view at one control step: u8 RGB images (H, W, 3), row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct ViewImages {
    pub left: Vec<u8>,
    /// Absent for monocular cameras.
    pub right: Option<Vec<u8>>,
    /// The left camera's z-depth (H * W, metres, 0 for no return), when the rig has it.
    pub depth: Option<Vec<f32>>,
}

/// Everything observed at one control step.
#[derive(Debug, Clone, PartialEq)]
pub struct StepInputs {
    /// One entry per policy view, in the policy's order.
    pub views: Vec<ViewImages>,
    /// (Ds) in data units.
    pub state: Vec<f32>,
}

/// The last To steps of one episode, oldest first. The first step of an episode fills the whole
/// history (Diffusion Policy's padding at reset), so the policy can act from the first frame.
#[derive(Debug, Clone)]
pub struct ObsHistory {
    steps: VecDeque<StepInputs>,
    /// The frame each step is: the padding copies of an episode's first step, and a step equal to
    /// the one before it, share its id.
    frame_ids: VecDeque<u64>,
    next_frame: u64,
    obs_steps: usize,
    /// Encoder features (1, F) of frames still in the history, by frame id.
    features: Vec<(u64, Tensor<2>)>,
}

impl ObsHistory {
    /// An empty history of To = `obs_steps`.
    pub fn new(obs_steps: usize) -> Self {
        Self {
            steps: VecDeque::with_capacity(obs_steps),
            frame_ids: VecDeque::with_capacity(obs_steps),
            next_frame: 0,
            obs_steps: obs_steps.max(1),
            features: Vec::new(),
        }
    }

    /// Appends a step, dropping the oldest; an empty history is filled with copies of it. A step
    /// equal to the newest one is the same frame (its features are computed once): so a stacked
    /// history a client padded itself (the first request of an episode) is encoded as the padded
    /// history of a local rollout is, and a served policy acts as the local one does, bit for bit.
    pub fn push(&mut self, step: StepInputs) {
        let repeated = self.steps.back() == Some(&step);
        let id = match self.frame_ids.back() {
            Some(&newest) if repeated => newest,
            _ => {
                self.next_frame += 1;
                self.next_frame - 1
            }
        };
        while self.steps.len() + 1 < self.obs_steps {
            self.steps.push_back(step.clone());
            self.frame_ids.push_back(id);
        }
        if self.steps.len() == self.obs_steps {
            self.steps.pop_front();
            self.frame_ids.pop_front();
        }
        self.steps.push_back(step);
        self.frame_ids.push_back(id);
        let ids = &self.frame_ids;
        self.features.retain(|(frame, _)| ids.contains(frame));
    }

    /// Forgets the episode (a reset).
    pub fn clear(&mut self) {
        self.steps.clear();
        self.frame_ids.clear();
        self.features.clear();
    }

    /// The frame id of each step, oldest first.
    pub(crate) fn frame_ids(&self) -> Vec<u64> {
        self.frame_ids.iter().copied().collect()
    }

    /// The stored encoder features (1, F) of frame `id`.
    pub(crate) fn features(&self, id: u64) -> Option<Tensor<2>> {
        self.features
            .iter()
            .find(|(f, _)| *f == id)
            .map(|(_, t)| t.clone())
    }

    /// Keeps the encoder features (1, F) of frame `id` while it is in the history.
    pub(crate) fn store_features(&mut self, id: u64, features: Tensor<2>) {
        if self.frame_ids.contains(&id) {
            self.features.retain(|(f, _)| *f != id);
            self.features.push((id, features));
        }
    }

    pub fn is_empty(&self) -> bool {
        self.steps.is_empty()
    }

    pub fn steps(&self) -> impl Iterator<Item = &StepInputs> {
        self.steps.iter()
    }

    /// The state of every step as a batch of one: (1, To, Ds) in data units.
    pub(crate) fn state(&self, device: &Device) -> Tensor<3> {
        let ds = self.steps.front().map_or(0, |s| s.state.len());
        let values: Vec<f32> = self.steps.iter().flat_map(|s| s.state.iter().copied()).collect();
        Tensor::from_data(TensorData::new(values, [1, self.steps.len(), ds]), device)
    }

    /// The history as a batch of one: images (1, To, 3, H, W) in [-1, 1], state (1, To, Ds).
    /// Every image must be `image_size` (H, W) and every step must have the same views.
    pub fn batch(&self, image_size: [usize; 2], device: &Device) -> ObsBatch {
        let all: Vec<usize> = (0..self.steps.len()).collect();
        self.batch_of(&all, image_size, device)
    }

    /// The steps at `positions` (oldest first is 0) as a batch of one: images (1, k, 3, H, W),
    /// state (1, k, Ds).
    pub(crate) fn batch_of(&self, positions: &[usize], [h, w]: [usize; 2], device: &Device) -> ObsBatch {
        let steps: Vec<&StepInputs> = positions.iter().filter_map(|&p| self.steps.get(p)).collect();
        let to = steps.len();
        let views = steps.first().map_or(0, |s| s.views.len());
        let stack = |pick: &dyn Fn(&StepInputs) -> &[u8]| {
            let mut v = Vec::with_capacity(to * 3 * h * w);
            for step in &steps {
                push_chw(pick(step), [h, w], &mut v);
            }
            Tensor::<5>::from_data(TensorData::new(v, [1, to, 3, h, w]), device)
        };
        let has_right = |i: usize| steps.iter().all(|s| s.views[i].right.is_some());
        let depth = |i: usize| {
            let depths: Option<Vec<&Vec<f32>>> = steps.iter().map(|s| s.views[i].depth.as_ref()).collect();
            depths.map(|depths| {
                let v: Vec<f32> = depths.into_iter().flatten().copied().collect();
                Tensor::<4>::from_data(TensorData::new(v, [1, to, h, w]), device)
            })
        };
        let state_dim = steps.first().map_or(0, |s| s.state.len());
        ObsBatch {
            views: (0..views)
                .map(|i| ViewFrames {
                    left: stack(&|s: &StepInputs| &s.views[i].left),
                    right: has_right(i)
                        .then(|| stack(&|s: &StepInputs| s.views[i].right.as_deref().unwrap_or_default())),
                    depth: depth(i),
                })
                .collect(),
            state: Tensor::from_data(
                TensorData::new(
                    steps
                        .iter()
                        .flat_map(|s| s.state.iter().copied())
                        .collect::<Vec<f32>>(),
                    [1, to, state_dim],
                ),
                device,
            ),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn step(value: u8) -> StepInputs {
        StepInputs {
            views: vec![ViewImages {
                left: vec![value; 3],
                right: Some(vec![255 - value; 3]),
                depth: Some(vec![f32::from(value)]),
            }],
            state: vec![f32::from(value)],
        }
    }

    #[test]
    fn first_step_fills_the_history_and_later_steps_shift_it() {
        let mut history = ObsHistory::new(3);
        history.push(step(1));
        let states: Vec<f32> = history.steps().map(|s| s.state[0]).collect();
        assert_eq!(states, [1.0, 1.0, 1.0]);
        history.push(step(2));
        history.push(step(3));
        history.push(step(4));
        let states: Vec<f32> = history.steps().map(|s| s.state[0]).collect();
        assert_eq!(states, [2.0, 3.0, 4.0]);
        history.clear();
        history.push(step(9));
        let states: Vec<f32> = history.steps().map(|s| s.state[0]).collect();
        assert_eq!(states, [9.0, 9.0, 9.0]);
    }

    #[test]
    fn a_step_equal_to_the_newest_is_the_same_frame() {
        // A client that stacks its own padding sends the first frame twice: one frame, as when
        // the history pads it.
        let (mut padded, mut stacked) = (ObsHistory::new(2), ObsHistory::new(2));
        padded.push(step(1));
        stacked.push(step(1));
        stacked.push(step(1));
        assert_eq!(padded.frame_ids(), stacked.frame_ids());
        stacked.push(step(2));
        let ids = stacked.frame_ids();
        assert_ne!(ids[0], ids[1], "a changed step is a new frame");
        // equal to an older step but not the newest: still a new frame
        stacked.push(step(1));
        assert!(!ids.contains(&stacked.frame_ids()[1]));
    }

    #[test]
    fn batch_has_the_documented_layout() {
        let device = Device::flex();
        let mut history = ObsHistory::new(2);
        history.push(step(0));
        history.push(step(255));
        let batch = history.batch([1, 1], &device);
        assert_eq!(batch.views[0].left.dims(), [1, 2, 3, 1, 1]);
        let left = batch.views[0]
            .left
            .clone()
            .into_data()
            .try_to_vec::<f32>()
            .unwrap_or_default();
        assert_eq!(left, [-1.0, -1.0, -1.0, 1.0, 1.0, 1.0]);
        let right = batch.views[0]
            .right
            .clone()
            .map(|r| r.into_data().try_to_vec::<f32>().unwrap_or_default());
        assert_eq!(right, Some(vec![1.0, 1.0, 1.0, -1.0, -1.0, -1.0]));
        let depth = batch.views[0]
            .depth
            .clone()
            .map(|d| (d.dims(), d.into_data().try_to_vec::<f32>().unwrap_or_default()));
        assert_eq!(depth, Some(([1, 2, 1, 1], vec![0.0, 255.0])));
        assert_eq!(batch.state.dims(), [1, 2, 1]);
    }
}
