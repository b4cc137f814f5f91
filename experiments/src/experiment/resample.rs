//! Bootstrap intervals, the Holm correction, Fisher's exact test on counts, and the
//! smallest effect an experiment of n runs per condition can detect.

use shared::rng::{self, Stream};
use statrs::distribution::{ContinuousCDF, StudentsT};
use statrs::function::factorial::ln_binomial;

/// Resamples of the bootstrap.
pub const BOOTSTRAP_RESAMPLES: usize = 10_000;

/// The percentile bootstrap 95 % interval of the mean of `v` (`B` resamples drawn from the
/// project's seeded stream `seed`, so the interval reproduces). `None` below 2 values.
pub fn bootstrap_mean_ci(v: &[f64], seed: u64) -> Option<(f64, f64)> {
    if v.len() < 2 {
        return None;
    }
    let mut g = rng::stream(seed, Stream::Aux(0xB007_0000));
    let n = v.len();
    let mut means: Vec<f64> = (0..BOOTSTRAP_RESAMPLES)
        .map(|_| {
            (0..n)
                .map(|_| v[rng::below(&mut g, n as u32) as usize])
                .sum::<f64>()
                / n as f64
        })
        .collect();
    means.sort_by(f64::total_cmp);
    let at = |q: f64| means[((q * (means.len() - 1) as f64).round() as usize).min(means.len() - 1)];
    Some((at(0.025), at(0.975)))
}

/// Holm's step-down adjustment of `p` (in the given order): the family-wise error rate
/// stays below the level at which the adjusted p-values are read.
pub fn holm(p: &[f64]) -> Vec<f64> {
    let m = p.len();
    let mut idx: Vec<usize> = (0..m).collect();
    idx.sort_by(|&a, &b| p[a].total_cmp(&p[b]));
    let mut out = vec![f64::NAN; m];
    let mut run: f64 = 0.0;
    for (k, &i) in idx.iter().enumerate() {
        if p[i].is_nan() {
            continue;
        }
        run = run.max(((m - k) as f64 * p[i]).min(1.0));
        out[i] = run;
    }
    out
}

/// Fisher's exact test, two-sided, of `a` successes in `n_a` against `b` in `n_b`: the
/// probability, with the margins fixed, of every table no more likely than the one seen.
pub fn fisher_exact(a: u64, n_a: u64, b: u64, n_b: u64) -> f64 {
    let k = a + b;
    let n = n_a + n_b;
    let lp = |x: u64| ln_binomial(k, x) + ln_binomial(n - k, n_a - x) - ln_binomial(n, n_a);
    let lo = k.saturating_sub(n_b);
    let hi = k.min(n_a);
    let seen = lp(a);
    let p: f64 = (lo..=hi)
        .map(lp)
        .filter(|&l| l <= seen + 1e-7)
        .map(f64::exp)
        .sum();
    p.min(1.0)
}

/// The smallest difference of means, in standard deviations, that a two-sided two-sample
/// t-test at `alpha` detects with probability `power` with `n` runs per condition
/// (`(t_{1 - alpha/2} + t_{power}) * sqrt(2 / n)`, df = 2n - 2).
pub fn detectable_effect(n: usize, alpha: f64, power: f64) -> f64 {
    let df = (2 * n).saturating_sub(2).max(1) as f64;
    let t = StudentsT::new(0.0, 1.0, df).map_or(f64::NAN, |d| {
        d.inverse_cdf(1.0 - alpha / 2.0) + d.inverse_cdf(power)
    });
    t * (2.0 / n as f64).sqrt()
}

/// The smallest count out of `n` that differs from `base` out of `n` at `alpha` by
/// Fisher's exact test, below and above `base` (`None`: no count does).
pub fn detectable_counts(base: u64, n: u64, alpha: f64) -> (Option<u64>, Option<u64>) {
    let below = (0..base)
        .rev()
        .find(|&k| fisher_exact(k, n, base, n) < alpha);
    let above = (base + 1..=n).find(|&k| fisher_exact(k, n, base, n) < alpha);
    (below, above)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn holm_by_the_textbook() {
        // R: p.adjust(c(0.01, 0.04, 0.03, 0.005), "holm") = 0.03 0.06 0.06 0.02.
        let h = holm(&[0.01, 0.04, 0.03, 0.005]);
        for (x, y) in h.iter().zip([0.03, 0.06, 0.06, 0.02]) {
            assert!((x - y).abs() < 1e-12, "{h:?}");
        }
        assert_eq!(holm(&[0.5]), vec![0.5]);
        assert_eq!(holm(&[0.6, 0.9]), vec![1.0, 1.0]);
    }

    #[test]
    fn fisher_by_hand() {
        // 5 of 10 against 0 of 10: the two extreme tables, 2 * C(15,10) / C(20,10).
        let p = fisher_exact(5, 10, 0, 10);
        assert!((p - 2.0 * 3003.0 / 184_756.0).abs() < 1e-12, "{p}");
        // The thesis's 5 of 10 against 2 of 10: far from significant (R: 0.3498).
        let p = fisher_exact(5, 10, 2, 10);
        assert!((p - 0.3498).abs() < 1e-4, "{p}");
        assert!((fisher_exact(3, 10, 3, 10) - 1.0).abs() < 1e-9);
        assert_eq!(detectable_counts(5, 10, 0.05), (Some(0), Some(10)));
    }

    #[test]
    fn detectable_effect_of_ten_runs() {
        // (t_0.975 + t_0.8 at 18 df) * sqrt(2 / 10) = (2.1009 + 0.8620) * 0.4472.
        let d = detectable_effect(10, 0.05, 0.8);
        assert!((d - 1.3251).abs() < 1e-3, "{d}");
    }

    #[test]
    fn bootstrap_intervals_cover_the_mean_and_reproduce() {
        let v: Vec<f64> = (0..40).map(|i| f64::from(i % 7)).collect();
        let (lo, hi) = bootstrap_mean_ci(&v, 3).expect("ci");
        let m = v.iter().sum::<f64>() / 40.0;
        assert!(lo < m && m < hi);
        // Close to the normal interval mean +- 1.96 se for a sample this size.
        let se = super::super::stats::std_error(&v);
        assert!(
            ((hi - lo) / (2.0 * 1.96 * se) - 1.0).abs() < 0.1,
            "{lo} {hi} {se}"
        );
        assert_eq!(bootstrap_mean_ci(&v, 3), Some((lo, hi)));
        assert_eq!(bootstrap_mean_ci(&[2.0, 2.0], 1), Some((2.0, 2.0)));
        assert!(bootstrap_mean_ci(&[1.0], 1).is_none());
    }
}
