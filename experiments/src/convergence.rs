//! Convergence time of a learning curve, defined objectively.
//!
//! The seeds compare "mean convergence times" without saying how a convergence time is
//! measured; this is our definition (also in docs/RESULTS.md, "Convergence time").
//!
//! Given the per-episode rewards `r[0..n]` of one run, of which `r[from..]` are episodes
//! on the target robot (`from = 0` except for IGAPS, whose earlier stages run smaller
//! robots whose rewards are not comparable: `from` is the first episode of its last
//! stage):
//!
//! 1. **Smoothing.** `s[i]` is the trailing moving average of the last `window` rewards
//!    up to episode `i`, over the target part only (fewer at its start).
//! 2. **Final level.** `F` is the mean reward of the last `final_fraction` of the run's
//!    episodes (at least `window` episodes, at most the target part).
//! 3. **Reference level.** `I` is the reward of the untrained (uniform random) policy on
//!    the target robot: given by the caller (the experiments measure it, as GAPS with
//!    alpha = 0), or else the mean of the first `window` episodes of the curve.
//! 4. **Did it learn?** A run learned when `F - I >= min_gain` (cells of displacement per
//!    episode). A run that did not learn has no convergence time (`None`); statistics
//!    count it as *censored* at `n` (the run's length, a lower bound), and report how many
//!    runs were censored.
//! 5. **Band.** `band = max(band_fraction * |F|, noise_se * sd / sqrt(window), min_band)`,
//!    where `sd` is the standard deviation of the rewards that define `F`: the band is at
//!    least `noise_se` standard errors of the moving average, so that the episode-to-
//!    episode noise of a stochastic policy's reward does not by itself keep a flat curve
//!    outside the band.
//! 6. **Convergence time** is the first episode `t >= from + window - 1` (a full window on
//!    the target robot) such that `|s[i] - F| <= band` for every `i >= t`: the smoothed
//!    reward enters the band around its final level and never leaves it again (a settling
//!    time). It is reported as a count of episodes, `t + 1`, counting every episode of the
//!    run (IGAPS's earlier stages included).
//!
//! 7. **Rise time** (a second, more lenient measure): the first episode `t >= from +
//!    window - 1` at which `s[t] >= F - band`, the smoothed reward's first arrival at the
//!    band (it may leave it again later), also as a count `t + 1`.
//!
//! Both sides of the band matter: a curve that overshoots and then falls back has not
//! settled until it stays near its final level. A run that is still climbing at the end
//! converges late by this definition (its final level is the end of the climb), which is
//! the honest reading: it had not settled earlier.

/// Parameters of the convergence-time definition.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ConvergenceRule {
    /// Moving-average window, episodes.
    pub window: usize,
    /// Share of the run at its end that defines the final level.
    pub final_fraction: f64,
    /// Half-width of the band around the final level, relative to |final level| ...
    pub band_fraction: f64,
    /// ... and at least this many standard errors of the moving average ...
    pub noise_se: f64,
    /// ... and at least this (cells).
    pub min_band: f64,
    /// A run learned when its final level exceeds its initial level by this much (cells).
    pub min_gain: f64,
}

impl Default for ConvergenceRule {
    fn default() -> Self {
        ConvergenceRule {
            window: 100,
            final_fraction: 0.1,
            band_fraction: 0.1,
            noise_se: 4.0,
            min_band: 0.25,
            min_gain: 1.0,
        }
    }
}

/// What [`ConvergenceRule::measure`] found on one curve.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Convergence {
    /// Episodes until convergence (`t + 1`), or `None` when the run did not learn.
    pub episodes: Option<usize>,
    /// Episodes until the smoothed reward first reached the band (rise time), or `None`.
    pub reach: Option<usize>,
    /// Final level F.
    pub final_level: f64,
    /// Initial level I.
    pub initial_level: f64,
    /// Half-width of the band.
    pub band: f64,
    /// Length of the curve.
    pub length: usize,
}

impl Convergence {
    /// The convergence time, with runs that did not learn censored at the curve's length.
    pub fn censored(&self) -> usize {
        self.episodes.unwrap_or(self.length)
    }

    /// The rise time, censored the same way.
    pub fn reach_censored(&self) -> usize {
        self.reach.unwrap_or(self.length)
    }
}

/// Trailing moving average with a window of `w` (shorter at the start).
pub fn moving_average(r: &[f64], w: usize) -> Vec<f64> {
    let w = w.max(1);
    let mut out = Vec::with_capacity(r.len());
    let mut acc = 0.0;
    for i in 0..r.len() {
        acc += r[i];
        if i >= w {
            acc -= r[i - w];
        }
        out.push(acc / (i + 1).min(w) as f64);
    }
    out
}

fn mean(v: &[f64]) -> f64 {
    if v.is_empty() {
        0.0
    } else {
        v.iter().sum::<f64>() / v.len() as f64
    }
}

impl ConvergenceRule {
    /// Measures the convergence of the curve `r` (one reward per episode), all of it on
    /// the target robot, with the first window as the reference level.
    pub fn measure(&self, r: &[f64]) -> Convergence {
        self.measure_from(r, 0, None)
    }

    /// Measures the convergence of `r` whose episodes from `from` on are on the target
    /// robot, against the reference level `reference` (the first window of `r[from..]`
    /// when `None`).
    pub fn measure_from(&self, r: &[f64], from: usize, reference: Option<f64>) -> Convergence {
        let n = r.len();
        let from = from.min(n);
        let part = &r[from..];
        let m = part.len();
        let w = self.window.max(1).min(m.max(1));
        let tail = ((n as f64 * self.final_fraction).ceil() as usize)
            .max(w)
            .min(m);
        let final_part = &part[m - tail..];
        let final_level = mean(final_part);
        let sd = if final_part.len() > 1 {
            (final_part
                .iter()
                .map(|x| (x - final_level).powi(2))
                .sum::<f64>()
                / (final_part.len() - 1) as f64)
                .sqrt()
        } else {
            0.0
        };
        let initial_level = reference.unwrap_or_else(|| mean(&part[..w.min(m)]));
        let band = (self.band_fraction * final_level.abs())
            .max(self.noise_se * sd / (w as f64).sqrt())
            .max(self.min_band);
        let mut out = Convergence {
            episodes: None,
            reach: None,
            final_level,
            initial_level,
            band,
            length: n,
        };
        if m == 0 || final_level - initial_level < self.min_gain {
            return out;
        }
        let s = moving_average(part, w);
        // Walk back from the end while the smoothed curve stays in the band.
        let mut t = m;
        while t > w - 1 && (s[t - 1] - final_level).abs() <= band {
            t -= 1;
        }
        // Every s[t..] is in the band (t == m only if the last point is outside it, which
        // a tail of at least one window rules out up to rounding; then report the end).
        out.episodes = Some(from + (t + 1).min(m));
        let rise = (w - 1..m)
            .find(|&i| s[i] >= final_level - band)
            .unwrap_or(m - 1);
        out.reach = Some(from + rise + 1);
        out
    }
}

/// Time to a common level: the first episode `t >= from + window - 1` at which the
/// trailing `window`-episode mean of `r[from..]` (the target robot's part) reaches
/// `level`, as a count of episodes `t + 1` counted from the run's start; `None` when it
/// never does (the run is censored at its length).
pub fn time_to_level(r: &[f64], from: usize, level: f64, window: usize) -> Option<usize> {
    let from = from.min(r.len());
    let part = &r[from..];
    let w = window.max(1);
    if part.len() < w {
        return None;
    }
    let s = moving_average(part, w);
    (w - 1..part.len())
        .find(|&i| s[i] >= level)
        .map(|i| from + i + 1)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn time_to_level_counts_from_the_start_and_censors() {
        // 0 for 500 episodes then 10: the 100-episode mean reaches 6 when 60 of the last
        // 100 are at 10, at index 559.
        let r: Vec<f64> = (0..2000)
            .map(|i| if i < 500 { 0.0 } else { 10.0 })
            .collect();
        assert_eq!(time_to_level(&r, 0, 6.0, 100), Some(560));
        assert_eq!(time_to_level(&r, 0, 11.0, 100), None);
        // From a later target part: its own smoothing, episodes counted from 0.
        assert_eq!(time_to_level(&r, 500, 6.0, 100), Some(600));
        assert_eq!(time_to_level(&r[..50], 0, 0.0, 100), None);
    }

    /// A deterministic pseudo-noise in [-a, a].
    fn noise(i: usize, a: f64) -> f64 {
        let x = (i as u64)
            .wrapping_mul(0x9E37_79B9_7F4A_7C15)
            .rotate_left(17)
            % 2001;
        (x as f64 / 1000.0 - 1.0) * a
    }

    fn rule() -> ConvergenceRule {
        ConvergenceRule::default()
    }

    #[test]
    fn moving_average_is_trailing() {
        let s = moving_average(&[1.0, 2.0, 3.0, 4.0], 2);
        assert_eq!(s, vec![1.0, 1.5, 2.5, 3.5]);
    }

    #[test]
    fn a_step_converges_right_after_the_step() {
        // 0 for 1000 episodes, then 10: the smoothed curve enters the band [9, 11] when
        // 90 of the last 100 episodes are at 10, i.e. at episode 1000 + 89.
        let r: Vec<f64> = (0..3000)
            .map(|i| if i < 1000 { 0.0 } else { 10.0 })
            .collect();
        let c = rule().measure(&r);
        assert_eq!(c.final_level, 10.0);
        assert_eq!(c.band, 1.0);
        assert_eq!(c.episodes, Some(1090));
        assert_eq!(c.reach, Some(1090));
    }

    #[test]
    fn a_linear_ramp_converges_where_it_nears_its_plateau() {
        // Ramp from 0 to 20 over 2000 episodes, then flat for 2000, with noise.
        let r: Vec<f64> = (0..4000)
            .map(|i| (i as f64 / 100.0).min(20.0) + noise(i, 1.0))
            .collect();
        let c = rule().measure(&r);
        let t = c.episodes.expect("learned") as f64;
        // The band is +-2 around 20; the trailing mean lags the ramp by ~50 episodes, so it
        // reaches 18 near episode 1850.
        assert!((1800.0..1900.0).contains(&t), "{t}");
    }

    #[test]
    fn a_noisy_plateau_converges_where_it_reaches_it() {
        // Up to 8 at once at episode 1000, then a very noisy reward (+-8) around 8: the
        // band widens to 4 standard errors of the moving average (sd 4.6 -> +-1.85).
        let r: Vec<f64> = (0..10_000)
            .map(|i| if i < 1000 { 0.0 } else { 8.0 + noise(i, 8.0) })
            .collect();
        let c = rule().measure(&r);
        assert!(c.band > 1.5 && c.band < 2.2, "{}", c.band);
        let t = c.episodes.expect("learned");
        assert!((1050..1200).contains(&t), "{t}");
    }

    #[test]
    fn a_flat_curve_never_learns_and_is_censored() {
        let r: Vec<f64> = (0..2000).map(|i| 0.5 + noise(i, 2.0)).collect();
        let c = rule().measure(&r);
        assert_eq!(c.episodes, None);
        assert_eq!(c.censored(), 2000);
    }

    #[test]
    fn an_overshoot_delays_convergence_until_it_settles() {
        // Up to 20 at episode 500, stays until 1500, then settles at 12 from 2000 on.
        let r: Vec<f64> = (0..4000)
            .map(|i| match i {
                0..=499 => 0.0,
                500..=1499 => 20.0,
                1500..=1999 => 16.0,
                _ => 12.0,
            })
            .collect();
        let c = rule().measure(&r);
        assert_eq!(c.final_level, 12.0);
        // Band +-1.2: the moving average falls to 13.2 once 70 of its last 100 episodes
        // are at 12, at episode index 2069, i.e. after 2070 episodes.
        assert_eq!(c.episodes, Some(2070));
        // It first reached 10.8 on its way up: 54 of 100 episodes at 20, index 553.
        assert_eq!(c.reach, Some(554));
    }

    #[test]
    fn a_curve_learning_at_once_converges_at_the_first_full_window() {
        let r: Vec<f64> = (0..1000).map(|_| 10.0).collect();
        // Initial level equals final level: no gain, so it "did not learn".
        assert_eq!(rule().measure(&r).episodes, None);
        let r: Vec<f64> = (0..1000).map(|i| if i == 0 { 0.0 } else { 10.0 }).collect();
        let c = ConvergenceRule {
            min_gain: 0.0,
            ..rule()
        };
        assert_eq!(c.measure(&r).episodes, Some(100));
    }

    #[test]
    fn a_later_target_part_is_measured_on_its_own_and_counted_from_zero() {
        // 500 episodes of a small robot at 30, then the target robot at 10 throughout: it
        // converges at its first full window, after 500 + 100 episodes.
        let r: Vec<f64> = (0..3000)
            .map(|i| if i < 500 { 30.0 } else { 10.0 })
            .collect();
        let c = rule().measure_from(&r, 500, Some(0.5));
        assert_eq!(c.final_level, 10.0);
        assert_eq!(c.initial_level, 0.5);
        assert_eq!(c.episodes, Some(600));
        // Measured naively over the whole curve it would "unlearn" (30 -> 10).
        assert_eq!(rule().measure(&r).episodes, None);
        // The reference decides whether it learned.
        assert_eq!(rule().measure_from(&r, 500, Some(9.5)).episodes, None);
    }

    #[test]
    fn short_and_empty_curves_do_not_panic() {
        assert_eq!(rule().measure_from(&[1.0, 2.0], 5, None).episodes, None);
        assert_eq!(rule().measure(&[]).episodes, None);
        let c = ConvergenceRule {
            min_gain: 0.5,
            ..rule()
        };
        let m = c.measure(&[0.0, 0.0, 5.0, 5.0]);
        assert!(m.episodes.is_none() || m.episodes <= Some(4));
    }
}
