//! Training windows over episodes (Diffusion Policy's `SequenceSampler`): each sample is T
//! consecutive frames; windows may start up to To-1 frames before an episode and end up to
//! Ta-1 frames after it, the missing frames replaced by the first or last one.

use rand::Rng;
use rand::seq::SliceRandom;

/// Frame indices (within one episode) of one training sample.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Window {
    pub episode: usize,
    /// T indices, edge-replicated at the episode's ends.
    pub frames: Vec<usize>,
}

#[derive(Debug, Clone)]
pub struct SequenceSampler {
    /// (episode, first frame, possibly negative).
    starts: Vec<(usize, isize)>,
    lengths: Vec<usize>,
    horizon: usize,
}

impl SequenceSampler {
    /// Windows of `horizon` frames over episodes of `lengths`, padded by `pad_before` (To-1) and
    /// `pad_after` (Ta-1).
    pub fn new(lengths: &[usize], horizon: usize, pad_before: usize, pad_after: usize) -> Self {
        let mut starts = Vec::new();
        for (e, &len) in lengths.iter().enumerate() {
            if len == 0 {
                continue;
            }
            let first = -(pad_before as isize);
            let last = len as isize - horizon as isize + pad_after as isize;
            for s in first..=last.max(first) {
                starts.push((e, s));
            }
        }
        Self {
            starts,
            lengths: lengths.to_vec(),
            horizon,
        }
    }

    pub fn len(&self) -> usize {
        self.starts.len()
    }

    pub fn is_empty(&self) -> bool {
        self.starts.is_empty()
    }

    pub fn window(&self, i: usize) -> Window {
        let (episode, start) = self.starts[i];
        let last = self.lengths[episode] as isize - 1;
        Window {
            episode,
            frames: (0..self.horizon as isize)
                .map(|t| (start + t).clamp(0, last) as usize)
                .collect(),
        }
    }

    /// A shuffled order of all windows (one epoch).
    pub fn epoch(&self, rng: &mut impl Rng) -> Vec<usize> {
        let mut order: Vec<usize> = (0..self.len()).collect();
        order.shuffle(rng);
        order
    }
}

/// Episode indices split into (train, validation): every `1 / fraction`-th episode validates.
pub fn split_episodes(n: usize, validation_fraction: f64) -> (Vec<usize>, Vec<usize>) {
    if validation_fraction <= 0.0 || n < 2 {
        return ((0..n).collect(), Vec::new());
    }
    let every = (1.0 / validation_fraction).round().max(2.0) as usize;
    (0..n).partition(|e| (e + 1) % every != 0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn windows_pad_by_replicating_the_edges() {
        // T 4, To 2 (pad 1 before), Ta 2 (pad 1 after), one episode of 5 frames.
        let s = SequenceSampler::new(&[5], 4, 1, 1);
        let all: Vec<Vec<usize>> = (0..s.len()).map(|i| s.window(i).frames).collect();
        assert_eq!(all.first().unwrap(), &vec![0, 0, 1, 2]);
        assert_eq!(all.last().unwrap(), &vec![2, 3, 4, 4]);
        assert_eq!(s.len(), 4); // starts -1..=2
    }

    #[test]
    fn an_episode_shorter_than_the_horizon_still_gives_windows() {
        let s = SequenceSampler::new(&[2], 16, 1, 7);
        assert!(!s.is_empty());
        assert!(s.window(0).frames.iter().all(|&f| f < 2));
    }

    #[test]
    fn split_by_episode() {
        let (train, val) = split_episodes(10, 0.1);
        assert_eq!(val, vec![9]);
        assert_eq!(train.len(), 9);
    }
}
