//! Two policies evaluated on the same episode seeds, compared seed by seed: how many episodes
//! both solve, each alone, or neither, and the exact McNemar test on the discordant ones (a
//! two-sided binomial test of "first only" against "second only" at one half). Pairing by
//! seed removes the episodes' own difficulty from the comparison, which two success rates
//! side by side do not.

use crate::{EpisodeResult, EvalError, EvalReport};

/// Episode outcomes of two evaluations on the same seeds.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct PairedCounts {
    pub both: usize,
    pub first_only: usize,
    pub second_only: usize,
    pub neither: usize,
}

impl PairedCounts {
    /// Pairs `first` and `second` episode by episode; an error names the seeds when the two
    /// were not evaluated on the same ones.
    pub fn of(first: &EvalReport, second: &EvalReport) -> Result<Self, EvalError> {
        Self::of_episodes(&first.episodes, &second.episodes)
    }

    /// [`Self::of`] on the two evaluations' episodes.
    pub fn of_episodes(first: &[EpisodeResult], second: &[EpisodeResult]) -> Result<Self, EvalError> {
        let seeds = |episodes: &[EpisodeResult]| {
            let mut s: Vec<u64> = episodes.iter().map(|e| e.seed).collect();
            s.sort_unstable();
            s
        };
        let (a, b) = (seeds(first), seeds(second));
        if a != b || a.windows(2).any(|w| w[0] == w[1]) {
            let range = |s: &[u64]| match (s.first(), s.last()) {
                (Some(lo), Some(hi)) => format!("{} episodes, seeds {lo}..={hi}", s.len()),
                _ => "no episodes".to_string(),
            };
            return Err(EvalError::Unsupported(format!(
                "a paired comparison needs the same episode seeds, each once: {} against {}",
                range(&a),
                range(&b)
            )));
        }
        let mut counts = Self::default();
        for episode in first {
            let other = second
                .iter()
                .find(|e| e.seed == episode.seed)
                .is_some_and(|e| e.success);
            match (episode.success, other) {
                (true, true) => counts.both += 1,
                (true, false) => counts.first_only += 1,
                (false, true) => counts.second_only += 1,
                (false, false) => counts.neither += 1,
            }
        }
        Ok(counts)
    }

    /// The counts of several pairs of evaluations pooled (every paired episode counted once).
    pub fn pooled(pairs: &[Self]) -> Self {
        pairs.iter().fold(Self::default(), |sum, p| Self {
            both: sum.both + p.both,
            first_only: sum.first_only + p.first_only,
            second_only: sum.second_only + p.second_only,
            neither: sum.neither + p.neither,
        })
    }

    pub fn episodes(&self) -> usize {
        self.both + self.first_only + self.second_only + self.neither
    }

    /// The exact two-sided McNemar p-value of these counts ([`exact_mcnemar`]).
    pub fn mcnemar_p(&self) -> f64 {
        exact_mcnemar(self.first_only, self.second_only)
    }
}

/// A p-value as reports print it: three decimals, or "< 0.001".
pub fn format_p(p: f64) -> String {
    if p < 0.001 {
        "< 0.001".to_string()
    } else {
        format!("{p:.3}")
    }
}

/// The exact two-sided McNemar p-value for `b` and `c` discordant pairs: twice the binomial
/// probability of a split at least as uneven, P(X <= min(b, c)) with X ~ Bin(b + c, 1/2),
/// capped at 1 (1 when there are no discordant pairs). Summed in log space, so it holds for
/// any number of pairs.
pub fn exact_mcnemar(b: usize, c: usize) -> f64 {
    let n = b + c;
    if n == 0 {
        return 1.0;
    }
    let ln_half_n = -(n as f64) * std::f64::consts::LN_2;
    // ln C(n, i), built up term by term
    let mut ln_choose = 0.0f64;
    let mut ln_terms = Vec::with_capacity(b.min(c) + 1);
    for i in 0..=b.min(c) {
        if i > 0 {
            ln_choose += ((n - i + 1) as f64).ln() - (i as f64).ln();
        }
        ln_terms.push(ln_choose + ln_half_n);
    }
    let max = ln_terms.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let tail = max.exp() * ln_terms.iter().map(|t| (t - max).exp()).sum::<f64>();
    (2.0 * tail).min(1.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn report(outcomes: &[(u64, bool)]) -> EvalReport {
        let episodes = outcomes
            .iter()
            .map(|&(seed, success)| EpisodeResult {
                seed,
                success,
                steps: 1,
                stage: None,
            })
            .collect();
        EvalReport::from_episodes(episodes, &[], 0.0)
    }

    #[test]
    fn exact_mcnemar_is_the_two_sided_binomial_tail() {
        // 6 against 0: 2 / 2^6
        assert!((exact_mcnemar(6, 0) - 0.03125).abs() < 1e-12);
        // 18 against 8: 2 * sum_{i<=8} C(26, i) / 2^26 = 2 * 2_533_987 / 67_108_864 (0.0755)
        let tail: u64 = (0..=8u64).map(|i| choose(26, i)).sum();
        assert_eq!(tail, 2_533_987);
        assert!((exact_mcnemar(18, 8) - 2.0 * tail as f64 / 2f64.powi(26)).abs() < 1e-12);
        assert!((exact_mcnemar(8, 18) - exact_mcnemar(18, 8)).abs() < 1e-15);
        // an even split and no discordant pairs are no evidence at all
        assert_eq!(exact_mcnemar(7, 7), 1.0);
        assert_eq!(exact_mcnemar(0, 0), 1.0);
        // thousands of pairs: no underflow, and a lopsided split is tiny but positive
        let p = exact_mcnemar(1200, 1000);
        assert!(p > 0.0 && p < 1e-4, "{p}");
        assert!((exact_mcnemar(2000, 2000) - 1.0).abs() < 1e-9);
        assert_eq!(format_p(exact_mcnemar(22, 3)), "< 0.001");
        assert_eq!(format_p(exact_mcnemar(15, 5)), "0.041");
    }

    fn choose(n: u64, k: u64) -> u64 {
        (0..k).fold(1, |acc, i| acc * (n - i) / (i + 1))
    }

    #[test]
    fn episodes_pair_by_seed_whatever_their_order() {
        let first = report(&[(1, true), (2, true), (3, false), (4, false), (5, true)]);
        let second = report(&[(5, false), (4, true), (3, false), (2, true), (1, false)]);
        let counts = PairedCounts::of(&first, &second).unwrap();
        assert_eq!(
            counts,
            PairedCounts {
                both: 1,
                first_only: 2,
                second_only: 1,
                neither: 1
            }
        );
        let pooled = PairedCounts::pooled(&[counts, counts]);
        assert_eq!((pooled.first_only, pooled.episodes()), (4, 10));
    }

    #[test]
    fn other_seeds_are_refused_with_both_ranges() {
        let first = report(&[(1, true), (2, true)]);
        let second = report(&[(1, true), (3, true)]);
        let e = PairedCounts::of(&first, &second).unwrap_err().to_string();
        assert!(e.contains("seeds 1..=2") && e.contains("seeds 1..=3"), "{e}");
        let twice = report(&[(1, true), (1, false)]);
        assert!(PairedCounts::of(&twice, &twice).is_err());
    }
}
