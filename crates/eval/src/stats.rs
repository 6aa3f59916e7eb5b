//! Statistics that respect how a benchmark is built: episodes are nested in samples
//! (one per noise seed) and samples in objects, so neither the seeds of a sample nor the
//! samples of an object are independent draws.
//!
//! - [`cluster_bootstrap`]: percentile intervals of a mean over episodes, resampling
//!   objects, then samples within each drawn object; a sample keeps all its seeds.
//! - [`sign_test`]: the exact two-sided sign test on per-sample differences.
//! - [`MDE_FACTOR`]: the smallest difference a paired comparison could detect at 80 %
//!   power, as a multiple of its bootstrap standard error.

use std::collections::BTreeMap;

/// Bootstrap replicates behind every interval.
pub const REPLICATES: usize = 2000;
/// The seed of the bootstrap's draws (fixed, so a table is the same every time it is
/// rendered from the same records).
pub const BOOTSTRAP_SEED: u64 = 0;
/// z(0.975) + z(0.80): a true difference of this many standard errors is found with a
/// two-sided 5 % test four times in five (normal approximation).
pub const MDE_FACTOR: f64 = 1.959_963_984_540_054 + 0.841_621_233_572_914_3;

/// One episode's value, with the cluster it belongs to.
#[derive(Debug, Clone, PartialEq)]
pub struct Episode<'a> {
    pub object: &'a str,
    pub sample: usize,
    pub value: f64,
}

/// A mean with its cluster-bootstrap interval and the counts behind it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    pub mean: f64,
    /// The 2.5 % and 97.5 % percentiles of the bootstrap means.
    pub lo: f64,
    pub hi: f64,
    /// The bootstrap means' standard deviation.
    pub se: f64,
    pub episodes: usize,
    pub samples: usize,
    pub objects: usize,
}

impl Estimate {
    pub fn empty() -> Self {
        Self {
            mean: f64::NAN,
            lo: f64::NAN,
            hi: f64::NAN,
            se: f64::NAN,
            episodes: 0,
            samples: 0,
            objects: 0,
        }
    }
}

/// The q-quantile of sorted values, interpolated linearly between order statistics
/// (numpy's default, "type 7").
pub fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let h = (sorted.len() - 1) as f64 * q;
    let (i, f) = (h.floor() as usize, h - h.floor());
    match sorted.get(i + 1) {
        Some(next) => sorted[i] + f * (next - sorted[i]),
        None => sorted[i],
    }
}

/// Objects (sorted by name) → samples (sorted by index) → their episodes' values in the
/// order given.
fn clusters<'a>(episodes: &[Episode<'a>]) -> Vec<Vec<Vec<f64>>> {
    let mut by: BTreeMap<&'a str, BTreeMap<usize, Vec<f64>>> = BTreeMap::new();
    for e in episodes {
        by.entry(e.object)
            .or_default()
            .entry(e.sample)
            .or_default()
            .push(e.value);
    }
    by.into_values()
        .map(|s| s.into_values().collect())
        .collect()
}

/// The mean over `episodes` and its two-level cluster-bootstrap interval: each of
/// `replicates` draws `O` objects with replacement from the `O` there are, and for each
/// drawn object as many of its samples with replacement as it has; every drawn sample
/// contributes all its episodes. Draws come from `util::SplitMix(seed)`, objects first
/// then their samples, in the order of the private `clusters`: the same records and
/// seed give the same interval.
pub fn cluster_bootstrap(episodes: &[Episode<'_>], replicates: usize, seed: u64) -> Estimate {
    if episodes.is_empty() {
        return Estimate::empty();
    }
    let c = clusters(episodes);
    let mean = episodes.iter().map(|e| e.value).sum::<f64>() / episodes.len() as f64;
    let mut rng = util::SplitMix(seed);
    let pick =
        |rng: &mut util::SplitMix, n: usize| ((rng.uniform() * n as f64) as usize).min(n - 1);
    let mut means: Vec<f64> = (0..replicates.max(1))
        .map(|_| {
            let (mut sum, mut count) = (0.0, 0usize);
            for _ in 0..c.len() {
                let object = &c[pick(&mut rng, c.len())];
                for _ in 0..object.len() {
                    let sample = &object[pick(&mut rng, object.len())];
                    sum += sample.iter().sum::<f64>();
                    count += sample.len();
                }
            }
            sum / count as f64
        })
        .collect();
    means.sort_by(f64::total_cmp);
    let m = means.iter().sum::<f64>() / means.len() as f64;
    let se = (means.iter().map(|x| (x - m).powi(2)).sum::<f64>() / means.len() as f64).sqrt();
    Estimate {
        mean,
        lo: quantile(&means, 0.025),
        hi: quantile(&means, 0.975),
        se,
        episodes: episodes.len(),
        samples: c.iter().map(Vec::len).sum(),
        objects: c.len(),
    }
}

/// The exact two-sided sign test: `plus` and `minus` non-zero differences; the
/// probability under "either sign as likely" (Binomial(plus + minus, ½)) of a split at
/// least as uneven, 2·P(X ≤ min) capped at 1. Summed in log space, so thousands of
/// pairs do not underflow. (McNemar's exact test is this test on discordant pairs.)
pub fn sign_test(plus: usize, minus: usize) -> f64 {
    let n = plus + minus;
    if n == 0 {
        return 1.0;
    }
    let k = plus.min(minus);
    // ln C(n, i) − n ln 2, term by term.
    let mut log_term = -(n as f64) * std::f64::consts::LN_2;
    let mut logs = Vec::with_capacity(k + 1);
    for i in 0..=k {
        logs.push(log_term);
        log_term += ((n - i) as f64).ln() - ((i + 1) as f64).ln();
    }
    let top = logs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let sum: f64 = logs.iter().map(|l| (l - top).exp()).sum();
    (2.0 * top.exp() * sum).min(1.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ep(object: &str, sample: usize, value: f64) -> Episode<'_> {
        Episode {
            object,
            sample,
            value,
        }
    }

    /// The bootstrap written out the plain way, from the same generator.
    fn by_hand(c: &[Vec<Vec<f64>>], reps: usize, seed: u64) -> Vec<f64> {
        let mut rng = util::SplitMix(seed);
        let mut out = Vec::new();
        for _ in 0..reps {
            let mut values = Vec::new();
            for _ in 0..c.len() {
                let o = ((rng.uniform() * c.len() as f64) as usize).min(c.len() - 1);
                for _ in 0..c[o].len() {
                    let s = ((rng.uniform() * c[o].len() as f64) as usize).min(c[o].len() - 1);
                    values.extend(&c[o][s]);
                }
            }
            out.push(values.iter().sum::<f64>() / values.len() as f64);
        }
        out.sort_by(f64::total_cmp);
        out
    }

    #[test]
    fn the_bootstrap_resamples_objects_then_samples_and_keeps_seeds_together() {
        // Two objects; "a" has two samples with two seeds each, "b" one sample.
        let e = [
            ep("b", 7, 0.0),
            ep("a", 1, 1.0),
            ep("a", 1, 1.0),
            ep("a", 2, 0.0),
            ep("a", 2, 1.0),
            ep("b", 7, 0.0),
        ];
        let est = cluster_bootstrap(&e, 500, 9);
        assert_eq!((est.episodes, est.samples, est.objects), (6, 3, 2));
        assert!((est.mean - 0.5).abs() < 1e-15);
        let c = vec![vec![vec![1.0, 1.0], vec![0.0, 1.0]], vec![vec![0.0, 0.0]]];
        let hand = by_hand(&c, 500, 9);
        assert_eq!(est.lo, quantile(&hand, 0.025));
        assert_eq!(est.hi, quantile(&hand, 0.975));
        // Every replicate is a mean of whole samples: draws of object b alone give 0,
        // of object a alone at most 1; nothing falls outside [0, 1].
        assert!(hand.iter().all(|m| (0.0..=1.0).contains(m)));
        assert!(hand.contains(&0.0) && hand.contains(&1.0));
    }

    #[test]
    fn with_one_sample_per_object_the_interval_spans_the_extreme_draws() {
        // Two objects of one episode each: a replicate is 0 (b twice, 1/4), 0.5 (1/2) or
        // 1 (a twice, 1/4), so the 2.5 % and 97.5 % percentiles are 0 and 1.
        let e = [ep("a", 0, 1.0), ep("b", 1, 0.0)];
        let est = cluster_bootstrap(&e, 4000, 3);
        assert_eq!((est.lo, est.hi), (0.0, 1.0));
        // The replicates' spread: sd of {0, ½, 1} with weights ¼, ½, ¼ = √(1/8).
        assert!((est.se - (0.125f64).sqrt()).abs() < 0.01, "{}", est.se);
        // A constant has no spread at all.
        let flat = [ep("a", 0, 2.0), ep("b", 1, 2.0), ep("b", 2, 2.0)];
        let c = cluster_bootstrap(&flat, 100, 1);
        assert_eq!((c.lo, c.mean, c.hi, c.se), (2.0, 2.0, 2.0, 0.0));
    }

    #[test]
    fn quantiles_interpolate_as_numpy_does() {
        let v = [1.0, 2.0, 4.0, 8.0];
        // numpy.quantile([1, 2, 4, 8], [0, 0.25, 0.5, 0.975, 1]) = 1, 1.75, 3, 7.7, 8.
        for (q, want) in [
            (0.0, 1.0),
            (0.25, 1.75),
            (0.5, 3.0),
            (0.975, 7.7),
            (1.0, 8.0),
        ] {
            assert!((quantile(&v, q) - want).abs() < 1e-12, "q {q}");
        }
    }

    #[test]
    fn the_sign_test_is_the_exact_binomial_tail() {
        // 8 of 9 one way: 2 · (C(9,0) + C(9,1)) / 2⁹ = 20 / 512.
        assert!((sign_test(8, 1) - 20.0 / 512.0).abs() < 1e-15);
        assert!((sign_test(1, 8) - 20.0 / 512.0).abs() < 1e-15);
        // 10 / 0: 2 / 1024. Balanced or empty: 1.
        assert!((sign_test(10, 0) - 2.0 / 1024.0).abs() < 1e-15);
        assert_eq!(sign_test(5, 5), 1.0);
        assert_eq!(sign_test(0, 0), 1.0);
        // 3 / 2: 2 · (1 + 5 + 10) / 32 = 1 (capped).
        assert!((sign_test(3, 2) - 1.0).abs() < 1e-12);
        // Large counts stay finite and tiny.
        let p = sign_test(3000, 2000);
        assert!(p > 0.0 && p < 1e-40, "{p}");
    }
}
