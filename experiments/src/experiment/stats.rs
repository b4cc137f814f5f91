//! The statistics of the experiments: means with standard errors, Welch's t-test and the
//! Mann-Whitney U test (two-sided). The distributions (Student's t, the normal) come from
//! `statrs`; the tests themselves are written out here so that every number can be
//! checked against the formulas.
//!
//! - Welch: `t = (m1 - m2) / sqrt(v1/n1 + v2/n2)` with sample variances, Welch-Satterthwaite
//!   degrees of freedom, p from Student's t distribution.
//! - Mann-Whitney: ranks with ties averaged, `U1 = R1 - n1 (n1 + 1) / 2`. Without ties and
//!   with both samples of at most 50, the p-value is exact (the null distribution of U by
//!   dynamic programming); with ties, the normal approximation with the tie correction of
//!   the variance and a continuity correction of 0.5.

use statrs::distribution::{ContinuousCDF, Normal, StudentsT};

/// Mean of `v` (0 when empty).
pub fn mean(v: &[f64]) -> f64 {
    if v.is_empty() {
        0.0
    } else {
        v.iter().sum::<f64>() / v.len() as f64
    }
}

/// Sample variance (n - 1 in the denominator; 0 below two values).
pub fn variance(v: &[f64]) -> f64 {
    if v.len() < 2 {
        return 0.0;
    }
    let m = mean(v);
    v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / (v.len() - 1) as f64
}

/// Standard error of the mean.
pub fn std_error(v: &[f64]) -> f64 {
    if v.len() < 2 {
        return 0.0;
    }
    (variance(v) / v.len() as f64).sqrt()
}

/// Median (0 when empty).
pub fn median(v: &[f64]) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    let mut s = v.to_vec();
    s.sort_by(|a, b| a.total_cmp(b));
    let n = s.len();
    if n % 2 == 1 {
        s[n / 2]
    } else {
        (s[n / 2 - 1] + s[n / 2]) / 2.0
    }
}

/// Two-sided p-value of Student's t with `df` degrees of freedom (statrs).
pub fn t_two_sided_p(t: f64, df: f64) -> f64 {
    if !t.is_finite() {
        return 0.0;
    }
    match StudentsT::new(0.0, 1.0, df) {
        Ok(d) => (2.0 * d.sf(t.abs())).clamp(0.0, 1.0),
        Err(_) => f64::NAN,
    }
}

/// Two-sided p-value of a standard normal z (statrs).
pub fn normal_two_sided_p(z: f64) -> f64 {
    let n = Normal::standard();
    (2.0 * n.sf(z.abs())).clamp(0.0, 1.0)
}

/// Welch's unequal-variances t-test.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Welch {
    pub t: f64,
    pub df: f64,
    pub p: f64,
}

/// Welch's t-test of `a` against `b` (two-sided). Needs two values in each sample.
pub fn welch(a: &[f64], b: &[f64]) -> Option<Welch> {
    if a.len() < 2 || b.len() < 2 {
        return None;
    }
    let (n1, n2) = (a.len() as f64, b.len() as f64);
    let (m1, m2) = (mean(a), mean(b));
    let (q1, q2) = (variance(a) / n1, variance(b) / n2);
    let se2 = q1 + q2;
    if se2 == 0.0 {
        let p = if m1 == m2 { 1.0 } else { 0.0 };
        let t = if m1 == m2 {
            0.0
        } else {
            f64::INFINITY.copysign(m1 - m2)
        };
        return Some(Welch {
            t,
            df: n1 + n2 - 2.0,
            p,
        });
    }
    let t = (m1 - m2) / se2.sqrt();
    let df = se2 * se2 / (q1 * q1 / (n1 - 1.0) + q2 * q2 / (n2 - 1.0));
    Some(Welch {
        t,
        df,
        p: t_two_sided_p(t, df),
    })
}

/// The Mann-Whitney U test.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MannWhitney {
    /// U of the first sample (the number of pairs where a beats b, ties counting half).
    pub u: f64,
    pub p: f64,
    /// True when p is exact (no ties), false for the normal approximation.
    pub exact: bool,
}

/// Number of arrangements of `m` a's and `n` b's by their U value: `out[u]`.
fn u_distribution(m: usize, n: usize) -> Vec<f64> {
    // f[i][j][u]: counts with i a's and j b's. Rolling over i.
    let max_u = m * n;
    let mut prev: Vec<Vec<f64>> = (0..=n)
        .map(|_| {
            let mut v = vec![0.0; max_u + 1];
            v[0] = 1.0;
            v
        })
        .collect(); // i = 0: only u = 0
    for _ in 0..m {
        let mut cur: Vec<Vec<f64>> = vec![vec![0.0; max_u + 1]; n + 1];
        cur[0][0] = 1.0;
        for j in 1..=n {
            for u in 0..=max_u {
                // Last element is an a (it beats all j b's: adds j) or a b.
                let from_a = if u >= j { prev[j][u - j] } else { 0.0 };
                let from_b = cur[j - 1][u];
                cur[j][u] = from_a + from_b;
            }
        }
        prev = cur;
    }
    prev[n].clone()
}

/// The two-sided Mann-Whitney U test of `a` against `b`.
pub fn mann_whitney(a: &[f64], b: &[f64]) -> Option<MannWhitney> {
    let (n1, n2) = (a.len(), b.len());
    if n1 == 0 || n2 == 0 {
        return None;
    }
    let mut all: Vec<(f64, usize)> = a
        .iter()
        .map(|&x| (x, 0))
        .chain(b.iter().map(|&x| (x, 1)))
        .collect();
    all.sort_by(|x, y| x.0.total_cmp(&y.0));
    let n = all.len();
    let mut ranks = vec![0.0; n];
    let mut ties_term = 0.0;
    let mut i = 0;
    while i < n {
        let mut j = i;
        while j + 1 < n && all[j + 1].0 == all[i].0 {
            j += 1;
        }
        let r = (i + j) as f64 / 2.0 + 1.0;
        for rank in &mut ranks[i..=j] {
            *rank = r;
        }
        let t = (j - i + 1) as f64;
        ties_term += t * t * t - t;
        i = j + 1;
    }
    let r1: f64 = all
        .iter()
        .zip(&ranks)
        .filter(|(x, _)| x.1 == 0)
        .map(|(_, r)| r)
        .sum();
    let (f1, f2) = (n1 as f64, n2 as f64);
    let u1 = r1 - f1 * (f1 + 1.0) / 2.0;
    let u2 = f1 * f2 - u1;
    if ties_term == 0.0 && n1 <= 50 && n2 <= 50 {
        let dist = u_distribution(n1, n2);
        let total: f64 = dist.iter().sum();
        let umin = u1.min(u2).round() as usize;
        let tail: f64 = dist[..=umin].iter().sum::<f64>() / total;
        return Some(MannWhitney {
            u: u1,
            p: (2.0 * tail).min(1.0),
            exact: true,
        });
    }
    let nf = n as f64;
    let mu = f1 * f2 / 2.0;
    let var = f1 * f2 / 12.0 * ((nf + 1.0) - ties_term / (nf * (nf - 1.0)));
    if var <= 0.0 {
        return Some(MannWhitney {
            u: u1,
            p: 1.0,
            exact: false,
        });
    }
    let z = ((u1 - mu).abs() - 0.5).max(0.0) / var.sqrt();
    Some(MannWhitney {
        u: u1,
        p: normal_two_sided_p(z),
        exact: false,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol
    }

    #[test]
    fn distributions_match_tables() {
        // Student's t: two-sided 5% critical values.
        assert!(close(t_two_sided_p(2.228_138_85, 10.0), 0.05, 1e-6));
        assert!(close(t_two_sided_p(2.0, 10.0), 0.073_388_9, 1e-6));
        assert!(close(t_two_sided_p(1.959_964, 1e7), 0.05, 1e-5));
        assert!(close(t_two_sided_p(0.0, 5.0), 1.0, 1e-12));
        // The normal tail.
        assert!(close(normal_two_sided_p(1.959_964), 0.05, 1e-6));
        assert!(close(normal_two_sided_p(-2.575_829), 0.01, 1e-6));
    }

    #[test]
    fn welch_by_hand() {
        // m1 = 3, v1 = 2.5; m2 = 6, v2 = 10; se^2 = 2.5; t = -3 / sqrt(2.5).
        let w = welch(&[1.0, 2.0, 3.0, 4.0, 5.0], &[2.0, 4.0, 6.0, 8.0, 10.0]).expect("test");
        assert!(close(w.t, -3.0 / 2.5f64.sqrt(), 1e-12));
        assert!(close(w.df, 6.25 / (0.0625 + 1.0), 1e-12));
        assert!(close(w.p, t_two_sided_p(w.t, w.df), 1e-15));
        assert!(w.p > 0.1 && w.p < 0.12, "{}", w.p);
        assert!(welch(&[1.0], &[2.0, 3.0]).is_none());
        assert_eq!(welch(&[1.0, 1.0], &[1.0, 1.0]).map(|w| w.p), Some(1.0));
    }

    #[test]
    fn mann_whitney_exact_and_approximate() {
        // Complete separation of two samples of 5: p = 2 / C(10, 5) = 2 / 252.
        let m =
            mann_whitney(&[1.0, 2.0, 3.0, 4.0, 5.0], &[6.0, 7.0, 8.0, 9.0, 10.0]).expect("test");
        assert!(m.exact);
        assert_eq!(m.u, 0.0);
        assert!(close(m.p, 2.0 / 252.0, 1e-12));
        // ... of two samples of 10: 2 / C(20, 10).
        let a: Vec<f64> = (0..10).map(f64::from).collect();
        let b: Vec<f64> = (10..20).map(f64::from).collect();
        assert!(close(
            mann_whitney(&a, &b).expect("test").p,
            2.0 / 184_756.0,
            1e-15
        ));
        // Identical distributions in interleaved order: p = 1 at the centre.
        let m = mann_whitney(&[1.0, 4.0], &[2.0, 3.0]).expect("test");
        assert_eq!(m.u, 2.0);
        assert_eq!(m.p, 1.0);
        // With ties: the normal approximation (U = 3 of 9 here, by hand).
        let m = mann_whitney(&[1.0, 2.0, 2.0], &[2.0, 3.0, 4.0]).expect("test");
        assert!(!m.exact);
        assert_eq!(m.u, 1.0); // a = 1 beats nothing, each a = 2 ties the b = 2: 0.5 + 0.5
        assert!(m.p > 0.1 && m.p < 1.0);
    }

    #[test]
    fn u_distribution_sums_to_the_binomial() {
        let d = u_distribution(4, 3);
        assert_eq!(d.iter().sum::<f64>(), 35.0);
        assert_eq!(d.len(), 13);
        assert_eq!(d[0], 1.0);
        assert_eq!(d[12], 1.0);
    }
}
