//! Random crop at train time, center crop at eval. For a stereo pair the left and right images
//! of one sample share the offset (stereo-consistent), so disparity survives; samples differ.

use burn::prelude::*;
use rand::{Rng, RngCore};

/// Which crop an encoder takes of each image.
pub enum Crop<'a> {
    /// Train-time augmentation: offsets drawn from the RNG.
    Random(&'a mut dyn RngCore),
    /// Evaluation and deployment: the center crop.
    Center,
}

impl Crop<'_> {
    /// The training RNG (`Random` is the training mode): what other train-time augmentations
    /// draw from; `None` at evaluation.
    pub fn training_rng(&mut self) -> Option<&mut dyn RngCore> {
        match self {
            Self::Random(rng) => Some(&mut **rng),
            Self::Center => None,
        }
    }

    /// Crop offsets (row, col) of `n` samples of images of `size` cropped to `crop`.
    pub fn offsets(&mut self, n: usize, size: [usize; 2], crop: [usize; 2]) -> Vec<[usize; 2]> {
        let range = [size[0] - crop[0], size[1] - crop[1]];
        match self {
            Self::Random(rng) => (0..n)
                .map(|_| [rng.random_range(0..=range[0]), rng.random_range(0..=range[1])])
                .collect(),
            Self::Center => vec![[range[0] / 2, range[1] / 2]; n],
        }
    }
}

/// Crops every image of (N, C, H, W) at its own offset -> (N, C, ch, cw).
pub fn crop_at(images: Tensor<4>, offsets: &[[usize; 2]], crop: [usize; 2]) -> Tensor<4> {
    let [n, c, _, _] = images.dims();
    debug_assert_eq!(n, offsets.len());
    let same = offsets.windows(2).all(|w| w[0] == w[1]);
    if same && let Some(&[r, k]) = offsets.first() {
        return images.slice([0..n, 0..c, r..r + crop[0], k..k + crop[1]]);
    }
    let crops = offsets
        .iter()
        .enumerate()
        .map(|(i, &[r, k])| {
            images
                .clone()
                .slice([i..i + 1, 0..c, r..r + crop[0], k..k + crop[1]])
        })
        .collect();
    Tensor::cat(crops, 0)
}

/// Frames of one camera, (B, To, C, H, W) -> (B*To, C, h, w), each frame cropped at its offset.
pub fn crop_frames(frames: Tensor<5>, offsets: &[[usize; 2]], crop: [usize; 2]) -> Tensor<4> {
    let [b, to, c, h, w] = frames.dims();
    crop_at(frames.reshape([b * to, c, h, w]), offsets, crop)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn stereo_pair_shares_offsets_samples_differ() {
        let device = Device::flex();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        let offsets = Crop::Random(&mut rng).offsets(8, [20, 20], [18, 18]);
        assert!(
            offsets.windows(2).any(|w| w[0] != w[1]),
            "samples should get different offsets"
        );
        // Left and right are cropped with the same offsets: a pixel-exact shift stays exact.
        let image: Vec<f32> = (0..8 * 20 * 20).map(|i| (i % 20) as f32).collect(); // value = column
        let left = Tensor::<4>::from_data(TensorData::new(image, [8, 1, 20, 20]), &device);
        let right = left.clone() - 1.0; // the same scene, one column of disparity
        let (l, r) = (
            crop_at(left, &offsets, [18, 18]),
            crop_at(right, &offsets, [18, 18]),
        );
        let diff = (l.clone() - r).into_data().try_to_vec::<f32>().unwrap();
        assert!(diff.iter().all(|&d| (d - 1.0).abs() < 1e-6));
        // Each sample's crop starts at its own column offset.
        let first_col = l
            .slice([0..8, 0..1, 0..1, 0..1])
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        for (v, o) in first_col.iter().zip(&offsets) {
            assert_eq!(*v as usize, o[1]);
        }
        assert_eq!(Crop::Center.offsets(3, [20, 20], [18, 18]), vec![[1, 1]; 3]);
    }
}
