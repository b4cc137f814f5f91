//! Times that may be censored: a run that never reaches the common level is known only to
//! take longer than its length. Kaplan-Meier survival curves and medians, and the log-rank
//! test between two conditions (no Rust crate we could find does these well; they are
//! short, and tested below against the textbook example, Freireich's 6-MP data).

use statrs::distribution::{ChiSquared, ContinuousCDF};

/// One observation: the time, and whether the event happened then (`false`: censored,
/// the event had not happened by then).
pub type Obs = (f64, bool);

/// A Kaplan-Meier estimate: `S(t)` just after each distinct event time, and Greenwood's
/// sum `sum d / (n (n - d))` up to it (the variance of `ln S(t)`; it stops growing once
/// `S(t)` reaches 0, where the term is infinite and the band is 0 anyway).
#[derive(Clone, Debug, PartialEq)]
pub struct KaplanMeier {
    pub times: Vec<f64>,
    pub survival: Vec<f64>,
    pub greenwood: Vec<f64>,
}

/// The Kaplan-Meier estimator of `obs` (ties: events before censorings at the same time).
pub fn kaplan_meier(obs: &[Obs]) -> KaplanMeier {
    let mut v = obs.to_vec();
    v.sort_by(|a, b| a.0.total_cmp(&b.0).then(b.1.cmp(&a.1)));
    let mut at_risk = v.len() as f64;
    let mut s = 1.0;
    let mut green = 0.0;
    let mut km = KaplanMeier {
        times: Vec::new(),
        survival: Vec::new(),
        greenwood: Vec::new(),
    };
    let mut i = 0;
    while i < v.len() {
        let t = v[i].0;
        let (mut d, mut n) = (0.0, 0.0);
        while i < v.len() && v[i].0 == t {
            n += 1.0;
            if v[i].1 {
                d += 1.0;
            }
            i += 1;
        }
        if d > 0.0 {
            s *= 1.0 - d / at_risk;
            if s > 0.0 {
                green += d / (at_risk * (at_risk - d));
            }
            km.times.push(t);
            km.survival.push(s);
            km.greenwood.push(green);
        }
        at_risk -= n;
    }
    km
}

impl KaplanMeier {
    /// The median: the first time at which `S(t) <= 0.5` (`None`: not reached, more than
    /// half the runs censored before the event).
    pub fn median(&self) -> Option<f64> {
        self.quantile(0.5)
    }

    /// Brookmeyer and Crowley's interval for the median at the normal quantile `z` (1.96
    /// for 95 %): the first times at which the lower and the upper pointwise band of
    /// `S(t)`, on the log-log scale with Greenwood's variance, reach 0.5 (`None`: not
    /// reached, an open end).
    pub fn median_interval(&self, z: f64) -> (Option<f64>, Option<f64>) {
        let (mut lo, mut hi) = (None, None);
        for ((&t, &s), &green) in self.times.iter().zip(&self.survival).zip(&self.greenwood) {
            let (s_lo, s_hi) = if s <= 0.0 {
                (0.0, 0.0)
            } else if s >= 1.0 {
                (1.0, 1.0)
            } else {
                let se = green.sqrt() / s.ln().abs();
                (s.powf((z * se).exp()), s.powf((-z * se).exp()))
            };
            if lo.is_none() && s_lo <= 0.5 + 1e-12 {
                lo = Some(t);
            }
            if hi.is_none() && s_hi <= 0.5 + 1e-12 {
                hi = Some(t);
            }
        }
        (lo, hi)
    }

    /// The first time at which `S(t) <= 1 - q`.
    pub fn quantile(&self, q: f64) -> Option<f64> {
        self.times
            .iter()
            .zip(&self.survival)
            .find(|(_, &s)| s <= 1.0 - q + 1e-12)
            .map(|(&t, _)| t)
    }
}

/// The log-rank test of two samples.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LogRank {
    /// Observed minus expected events of the first sample.
    pub o_minus_e: f64,
    pub chi2: f64,
    pub p: f64,
}

/// The log-rank (Mantel-Cox) test of `a` against `b`: chi-square with one degree of
/// freedom, p from statrs. `None` when no event happened at all.
pub fn log_rank(a: &[Obs], b: &[Obs]) -> Option<LogRank> {
    let mut all: Vec<(f64, bool, usize)> = a
        .iter()
        .map(|&(t, e)| (t, e, 0))
        .chain(b.iter().map(|&(t, e)| (t, e, 1)))
        .collect();
    all.sort_by(|x, y| x.0.total_cmp(&y.0));
    let (mut n1, mut n2) = (a.len() as f64, b.len() as f64);
    let (mut oe, mut var) = (0.0, 0.0);
    let mut i = 0;
    while i < all.len() {
        let t = all[i].0;
        let (mut d1, mut d2, mut c1, mut c2) = (0.0, 0.0, 0.0, 0.0);
        while i < all.len() && all[i].0 == t {
            let (_, e, g) = all[i];
            match (e, g) {
                (true, 0) => d1 += 1.0,
                (true, _) => d2 += 1.0,
                (false, 0) => c1 += 1.0,
                (false, _) => c2 += 1.0,
            }
            i += 1;
        }
        let d = d1 + d2;
        let n = n1 + n2;
        if d > 0.0 && n > 0.0 {
            oe += d1 - d * n1 / n;
            if n > 1.0 {
                var += d * (n1 / n) * (n2 / n) * (n - d) / (n - 1.0);
            }
        }
        n1 -= d1 + c1;
        n2 -= d2 + c2;
    }
    if var <= 0.0 {
        return None;
    }
    let chi2 = oe * oe / var;
    let p = ChiSquared::new(1.0).map_or(f64::NAN, |c| c.sf(chi2));
    Some(LogRank {
        o_minus_e: oe,
        chi2,
        p,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Freireich et al. (1963), remission times in weeks, the textbook example of
    /// survival analysis (e.g. Kleinbaum & Klein): 6-MP (with censored times) against
    /// placebo (all events).
    fn six_mp() -> Vec<Obs> {
        let t = [
            (6, true),
            (6, true),
            (6, true),
            (6, false),
            (7, true),
            (9, false),
            (10, true),
            (10, false),
            (11, false),
            (13, true),
            (16, true),
            (17, false),
            (19, false),
            (20, false),
            (22, true),
            (23, true),
            (25, false),
            (32, false),
            (32, false),
            (34, false),
            (35, false),
        ];
        t.iter().map(|&(t, e)| (f64::from(t), e)).collect()
    }

    fn placebo() -> Vec<Obs> {
        [
            1, 1, 2, 2, 3, 4, 4, 5, 5, 8, 8, 8, 8, 11, 11, 12, 12, 15, 17, 22, 23,
        ]
        .iter()
        .map(|&t| (f64::from(t), true))
        .collect()
    }

    #[test]
    fn kaplan_meier_of_the_6mp_data() {
        let km = kaplan_meier(&six_mp());
        // The textbook table: S = 0.857 after week 6, 0.807 after 7, 0.753 after 10,
        // 0.690 after 13, 0.627 after 16, 0.538 after 22, 0.448 after 23.
        let want = [
            (6.0, 0.857),
            (7.0, 0.807),
            (10.0, 0.753),
            (13.0, 0.690),
            (16.0, 0.627),
            (22.0, 0.538),
            (23.0, 0.448),
        ];
        assert_eq!(km.times.len(), want.len());
        for ((t, s), (wt, ws)) in km.times.iter().zip(&km.survival).zip(want) {
            assert_eq!(*t, wt);
            assert!((s - ws).abs() < 5e-4, "S({t}) = {s}, textbook {ws}");
        }
        assert_eq!(km.median(), Some(23.0));
        assert_eq!(kaplan_meier(&placebo()).median(), Some(8.0));
        // Everything censored: no median.
        assert_eq!(kaplan_meier(&[(5.0, false), (6.0, false)]).median(), None);
    }

    #[test]
    fn log_rank_of_the_6mp_data() {
        // The textbook value: chi-square 16.79 on 1 degree of freedom, p = 4.2e-5
        // (placebo: 21 observed, 10.75 expected).
        let lr = log_rank(&placebo(), &six_mp()).expect("events");
        assert!((lr.chi2 - 16.79).abs() < 0.01, "{}", lr.chi2);
        assert!(
            (lr.o_minus_e - (21.0 - 10.75)).abs() < 0.01,
            "{}",
            lr.o_minus_e
        );
        assert!((lr.p - 4.17e-5).abs() < 0.05e-5, "{}", lr.p);
        // Symmetric, and 1 for identical samples.
        let back = log_rank(&six_mp(), &placebo()).expect("events");
        assert!((back.chi2 - lr.chi2).abs() < 1e-9);
        let same = log_rank(&placebo(), &placebo()).expect("events");
        assert!(same.chi2.abs() < 1e-12 && (same.p - 1.0).abs() < 1e-9);
        assert!(log_rank(&[(3.0, false)], &[(4.0, false)]).is_none());
    }
}
