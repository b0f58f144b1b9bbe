//! A batch of observations as the policy consumes it.

use burn::prelude::*;

use crate::PolicyError;

/// Which images of each camera view an encoder reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Sides {
    /// The left image alone (monocular encoders).
    Left,
    /// Left and right: a view without its right image is refused.
    Pair,
}

/// The images of one camera view over To steps: (B, To, 3, H, W), float in [-1, 1].
#[derive(Debug, Clone)]
pub struct ViewFrames {
    pub left: Tensor<5>,
    /// Absent for monocular cameras; stereo encoders refuse a view without it.
    pub right: Option<Tensor<5>>,
    /// The left camera's z-depth, (B, To, H, W) in metres, 0 where the sensor had no return;
    /// read by the depth and point-cloud encoders only (absent unless recorded).
    pub depth: Option<Tensor<4>>,
}

impl ViewFrames {
    /// A view of colour images only.
    pub fn new(left: Tensor<5>, right: Option<Tensor<5>>) -> Self {
        Self {
            left,
            right,
            depth: None,
        }
    }
}

/// Camera views and proprioceptive state of B samples over To steps.
#[derive(Debug, Clone)]
pub struct ObsBatch {
    pub views: Vec<ViewFrames>,
    /// (B, To, Ds) in data units.
    pub state: Tensor<3>,
}

impl ObsBatch {
    /// A batch with state only.
    pub fn state_only(state: Tensor<3>) -> Self {
        Self {
            views: Vec::new(),
            state,
        }
    }

    pub fn batch_size(&self) -> usize {
        self.state.dims()[0]
    }

    /// Batches of one episode each, (1, k_i, ...), as one (1, sum k_i, ...) along the step axis:
    /// the frames of several episodes through one encoder call (the encoder encodes every frame
    /// on its own). A side or depth is kept only when every batch has it; the batches must have
    /// passed the same [`Self::check_views`].
    pub fn cat_steps(batches: Vec<ObsBatch>) -> ObsBatch {
        let views = batches.first().map_or(0, |b| b.views.len());
        // Every batch's tensor of view v, joined along the steps; None if one lacks it.
        fn along_steps<const D: usize>(parts: Option<Vec<Tensor<D>>>) -> Option<Tensor<D>> {
            parts.map(|parts| Tensor::cat(parts, 1))
        }
        ObsBatch {
            views: (0..views)
                .map(|v| ViewFrames {
                    left: Tensor::cat(batches.iter().map(|b| b.views[v].left.clone()).collect(), 1),
                    right: along_steps(batches.iter().map(|b| b.views[v].right.clone()).collect()),
                    depth: along_steps(batches.iter().map(|b| b.views[v].depth.clone()).collect()),
                })
                .collect(),
            state: Tensor::cat(batches.iter().map(|b| b.state.clone()).collect(), 1),
        }
    }

    /// Checks every view against the expected count and image size (and its depth, when the
    /// encoder reads depth), naming the view and shape.
    pub fn check_views(
        &self,
        expected_views: usize,
        image_size: [usize; 2],
        sides: Sides,
        reads_depth: bool,
    ) -> Result<(), PolicyError> {
        if self.views.len() != expected_views {
            return Err(PolicyError::Shape {
                name: "views".into(),
                expected: vec![expected_views],
                found: vec![self.views.len()],
            });
        }
        let [b, to, _] = self.state.dims();
        for (v, view) in self.views.iter().enumerate() {
            let expected = [b, to, 3, image_size[0], image_size[1]];
            let mut images = vec![("left", &view.left)];
            match &view.right {
                Some(right) => images.push(("right", right)),
                None if sides == Sides::Pair => {
                    return Err(PolicyError::Data {
                        field: format!("view {v} right image"),
                        reason: "is missing; the stereo encoder needs both images of every view".into(),
                    });
                }
                None => {}
            }
            for (side, image) in images {
                if image.dims() != expected {
                    return Err(PolicyError::Shape {
                        name: format!("view {v} {side} image (B, To, 3, H, W)"),
                        expected: expected.to_vec(),
                        found: image.dims().to_vec(),
                    });
                }
            }
            if reads_depth {
                let depth = view.depth.as_ref().ok_or_else(|| PolicyError::Data {
                    field: format!("view {v} depth"),
                    reason: "is missing; this encoder reads the left camera's depth of every view \
                             (record datasets with `collect --depth`)"
                        .into(),
                })?;
                let expected = [b, to, image_size[0], image_size[1]];
                if depth.dims() != expected {
                    return Err(PolicyError::Shape {
                        name: format!("view {v} depth (B, To, H, W)"),
                        expected: expected.to_vec(),
                        found: depth.dims().to_vec(),
                    });
                }
            }
        }
        Ok(())
    }
}

/// u8 RGB pixels (H, W, 3) to (3, H, W) floats in [-1, 1], appended to `out` (the one place
/// camera images become model inputs: datasets and live rollouts alike).
pub fn push_chw(rgb: &[u8], [h, w]: [usize; 2], out: &mut Vec<f32>) {
    for c in 0..3 {
        for i in 0..h * w {
            out.push(f32::from(rgb[i * 3 + c]) / 127.5 - 1.0);
        }
    }
}
