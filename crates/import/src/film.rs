//! The UNet's FiLM condition in our order. Every residual block's `cond_encoder` Linear reads
//! `[step embedding (E), observation step 0 (W), step 1 (W), ...]`; within a step ours holds
//! `[camera 0, camera 1, ..., state]`, where a source may order the same values otherwise
//! (LeRobot: state first; Diffusion Policy: its `shape_meta` order). The columns of each weight
//! are permuted (the Mish before the Linear acts per value), and a bias-only FiLM becomes our
//! scale-and-bias FiLM with scale 1.

use std::path::Path;

use sp_policy::PolicyConfig;

use crate::ImportError;
use crate::tensors::NamedTensor;

/// Where each of our condition columns is in the source's condition.
#[derive(Debug, Clone)]
pub struct ConditionLayout {
    step_dim: usize,
    obs_steps: usize,
    /// Per observation step: our column k (of W) is the source's column `source_of[k]`.
    source_of: Vec<usize>,
}

/// A block of one step's condition: a name (a camera's or a state key's, or `cameras` for
/// all of them) and its width.
pub type Block<'a> = (&'a str, usize);

impl ConditionLayout {
    /// The source's step holds the state first, then the cameras' features (LeRobot).
    pub fn state_first(config: &PolicyConfig) -> Self {
        let (features, state) = (config.encoder.feature_dim(), config.state_dim);
        Self::new(
            config,
            &[("cameras", features), ("state", state)],
            &[("state", state), ("cameras", features)],
        )
    }

    /// Ours holds the blocks `ours` in order (the cameras, then the state), the source the same
    /// blocks in its order `source`; every block of ours must be in the source.
    pub fn new(config: &PolicyConfig, ours: &[Block<'_>], source: &[Block<'_>]) -> Self {
        Self::of(config.unet.step_embed_dim, config.obs_steps, ours, source)
    }

    fn of(step_dim: usize, obs_steps: usize, ours: &[Block<'_>], source: &[Block<'_>]) -> Self {
        let start = |name: &str| -> usize {
            source
                .iter()
                .take_while(|(n, _)| *n != name)
                .map(|(_, w)| w)
                .sum()
        };
        let source_of = ours
            .iter()
            .flat_map(|&(name, width)| {
                let from = start(name);
                from..from + width
            })
            .collect();
        Self {
            step_dim,
            obs_steps,
            source_of,
        }
    }

    fn width(&self) -> usize {
        self.source_of.len()
    }

    fn cond(&self) -> usize {
        self.step_dim + self.obs_steps * self.width()
    }

    /// Our column j of the whole condition -> the source's column.
    fn source_column(&self, j: usize) -> usize {
        if j < self.step_dim {
            return j;
        }
        let width = self.width();
        let (s, k) = ((j - self.step_dim) / width, (j - self.step_dim) % width);
        self.step_dim + s * width + self.source_of[k]
    }
}

/// A `cond_encoder` Linear weight (rows, E + To*W) or bias (rows) in our condition order, with
/// scale rows added when the source's FiLM has none (`film_scale` false).
pub fn reorder(
    tensor: NamedTensor,
    layout: &ConditionLayout,
    film_scale: bool,
    path: &Path,
) -> Result<NamedTensor, ImportError> {
    let cond = layout.cond();
    let is_weight = tensor.name.ends_with(".weight");
    let NamedTensor { name, shape, values } = tensor;
    if !is_weight && shape.len() != 1 {
        return Err(ImportError::key(
            path,
            &name,
            format!("has shape {shape:?}; a FiLM bias is one vector"),
        ));
    }
    if is_weight && (shape.len() != 2 || shape[1] != cond) {
        return Err(ImportError::key(
            path,
            &name,
            format!(
                "has shape {shape:?}; the condition is {cond} wide (step embedding {} + {} steps x {} observation values)",
                layout.step_dim,
                layout.obs_steps,
                layout.width()
            ),
        ));
    }
    let values = if is_weight {
        values
            .chunks_exact(cond)
            .flat_map(|row| (0..cond).map(move |j| row[layout.source_column(j)]))
            .collect()
    } else {
        values
    };
    if film_scale {
        return Ok(NamedTensor { name, shape, values });
    }
    // Bias-only FiLM as scale 1: rows [zeros; the source's] and biases [ones; the source's].
    let rows = shape[0];
    let (shape, values) = if is_weight {
        (vec![2 * rows, cond], [vec![0.0; rows * cond], values].concat())
    } else {
        (vec![2 * rows], [vec![1.0; rows], values].concat())
    };
    Ok(NamedTensor { name, shape, values })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn columns_follow_the_blocks_within_each_step() {
        // Ours: [camera a (2), camera b (1), state x (2)]; the source: [x, a, b].
        let ours = [("a", 2), ("b", 1), ("x", 2)];
        let source = [("x", 2), ("a", 2), ("b", 1)];
        let l = ConditionLayout::of(2, 2, &ours, &source);
        assert_eq!(l.source_of, vec![2, 3, 4, 0, 1]);
        // Step embedding kept, then each step permuted in place.
        let columns: Vec<usize> = (0..l.cond()).map(|j| l.source_column(j)).collect();
        assert_eq!(columns, vec![0, 1, 4, 5, 6, 2, 3, 9, 10, 11, 7, 8]);
        // The same order is the identity.
        let same = ConditionLayout::of(2, 2, &ours, &ours);
        assert_eq!(same.source_of, vec![0, 1, 2, 3, 4]);
    }

    #[test]
    fn a_bias_only_film_gets_unit_scales() {
        let l = ConditionLayout::of(2, 2, &[("a", 2)], &[("a", 2)]);
        let bias = NamedTensor::new("x.cond_encoder.1.bias", vec![2], vec![0.5, -0.5]);
        let out = reorder(bias, &l, false, Path::new("m")).unwrap();
        assert_eq!(out.shape, vec![4]);
        assert_eq!(out.values, vec![1.0, 1.0, 0.5, -0.5]);
        let weight = NamedTensor::new("x.cond_encoder.1.weight", vec![1, 5], vec![1.0; 5]);
        let err = reorder(weight, &l, true, Path::new("m")).unwrap_err().to_string();
        assert!(err.contains("6 wide"), "{err}");
    }
}
