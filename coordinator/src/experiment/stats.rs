//! The statistics of the experiments: means with standard errors, Welch's t-test and the
//! Mann-Whitney U test (two-sided), written out here so that every number can be checked
//! against the formulas.
//!
//! - Welch: `t = (m1 - m2) / sqrt(v1/n1 + v2/n2)` with sample variances, Welch-Satterthwaite
//!   degrees of freedom, p from Student's t distribution (regularized incomplete beta).
//! - Mann-Whitney: ranks with ties averaged, `U1 = R1 - n1 (n1 + 1) / 2`. Without ties and
//!   with both samples of at most 50, the p-value is exact (the null distribution of U by
//!   dynamic programming); with ties, the normal approximation with the tie correction of
//!   the variance and a continuity correction of 0.5.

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

/// ln Gamma(x) for x > 0 (Lanczos, g = 7, n = 9).
pub fn ln_gamma(x: f64) -> f64 {
    const G: [f64; 9] = [
        0.999_999_999_999_809_9,
        676.520_368_121_885_1,
        -1_259.139_216_722_402_8,
        771.323_428_777_653_1,
        -176.615_029_162_140_6,
        12.507_343_278_686_905,
        -0.138_571_095_265_720_12,
        9.984_369_578_019_572e-6,
        1.505_632_735_149_311_6e-7,
    ];
    if x < 0.5 {
        // Reflection.
        let pi = std::f64::consts::PI;
        return (pi / (pi * x).sin()).ln() - ln_gamma(1.0 - x);
    }
    let x = x - 1.0;
    let mut a = G[0];
    let t = x + 7.5;
    for (i, g) in G.iter().enumerate().skip(1) {
        a += g / (x + i as f64);
    }
    0.5 * (2.0 * std::f64::consts::PI).ln() + (x + 0.5) * t.ln() - t + a.ln()
}

/// Continued fraction of the incomplete beta function (modified Lentz).
fn beta_cf(a: f64, b: f64, x: f64) -> f64 {
    const TINY: f64 = 1e-300;
    let (qab, qap, qam) = (a + b, a + 1.0, a - 1.0);
    let mut c = 1.0;
    let mut d = 1.0 - qab * x / qap;
    if d.abs() < TINY {
        d = TINY;
    }
    d = 1.0 / d;
    let mut h = d;
    for m in 1..=300 {
        let m = f64::from(m);
        let m2 = 2.0 * m;
        let aa = m * (b - m) * x / ((qam + m2) * (a + m2));
        d = 1.0 + aa * d;
        if d.abs() < TINY {
            d = TINY;
        }
        c = 1.0 + aa / c;
        if c.abs() < TINY {
            c = TINY;
        }
        d = 1.0 / d;
        h *= d * c;
        let aa = -(a + m) * (qab + m) * x / ((a + m2) * (qap + m2));
        d = 1.0 + aa * d;
        if d.abs() < TINY {
            d = TINY;
        }
        c = 1.0 + aa / c;
        if c.abs() < TINY {
            c = TINY;
        }
        d = 1.0 / d;
        let del = d * c;
        h *= del;
        if (del - 1.0).abs() < 1e-15 {
            break;
        }
    }
    h
}

/// The regularized incomplete beta function I_x(a, b).
pub fn inc_beta(a: f64, b: f64, x: f64) -> f64 {
    if x <= 0.0 {
        return 0.0;
    }
    if x >= 1.0 {
        return 1.0;
    }
    let ln_front = ln_gamma(a + b) - ln_gamma(a) - ln_gamma(b) + a * x.ln() + b * (1.0 - x).ln();
    let front = ln_front.exp();
    if x < (a + 1.0) / (a + b + 2.0) {
        front * beta_cf(a, b, x) / a
    } else {
        1.0 - front * beta_cf(b, a, 1.0 - x) / b
    }
}

/// Two-sided p-value of Student's t with `df` degrees of freedom.
pub fn t_two_sided_p(t: f64, df: f64) -> f64 {
    if !t.is_finite() {
        return 0.0;
    }
    inc_beta(df / 2.0, 0.5, df / (df + t * t)).clamp(0.0, 1.0)
}

/// The complementary error function (Numerical Recipes' erfcc, relative error < 1.2e-7).
pub fn erfc(x: f64) -> f64 {
    let z = x.abs();
    let t = 1.0 / (1.0 + 0.5 * z);
    let r = t
        * (-z * z - 1.265_512_23
            + t * (1.000_023_68
                + t * (0.374_091_96
                    + t * (0.096_784_18
                        + t * (-0.186_288_06
                            + t * (0.278_868_07
                                + t * (-1.135_203_98
                                    + t * (1.488_515_87
                                        + t * (-0.822_152_23 + t * 0.170_872_77)))))))))
            .exp();
    if x >= 0.0 {
        r
    } else {
        2.0 - r
    }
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
        p: erfc(z / std::f64::consts::SQRT_2).min(1.0),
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
    fn special_functions_match_tables() {
        assert!(close(ln_gamma(5.0), 24f64.ln(), 1e-12));
        assert!(close(
            ln_gamma(0.5),
            std::f64::consts::PI.sqrt().ln(),
            1e-12
        ));
        // Student's t: two-sided 5% critical values.
        assert!(close(t_two_sided_p(2.228_138_85, 10.0), 0.05, 1e-6));
        assert!(close(t_two_sided_p(2.0, 10.0), 0.073_388_9, 1e-6));
        assert!(close(t_two_sided_p(1.959_964, 1e7), 0.05, 1e-5));
        assert!(close(t_two_sided_p(0.0, 5.0), 1.0, 1e-12));
        // The normal tail.
        assert!(close(
            erfc(1.959_964 / std::f64::consts::SQRT_2),
            0.05,
            1e-6
        ));
        assert!(close(inc_beta(2.0, 3.0, 0.4), 0.5248, 1e-4));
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
