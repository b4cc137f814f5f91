//! Drawing actions fast: a cache of each observation's probabilities and their cumulative
//! sums, valid while the parameters and beta stay the same (all of an episode). The GAPS
//! update of a table policy reads the same cached probabilities (they are the ones it
//! would compute), so each row's softmax is computed once per episode.

use crate::policy::Policy;
use rand_core::RngCore;

#[derive(Clone, Debug)]
pub struct Sampler {
    actions: usize,
    beta: f64,
    cdf: Vec<f64>,
    probs: Vec<f64>,
    valid: Vec<bool>,
}

impl Sampler {
    pub fn new(observations: usize, actions: usize, beta: f64) -> Sampler {
        Sampler {
            actions,
            beta,
            cdf: vec![0.0; observations * actions],
            probs: vec![0.0; observations * actions],
            valid: vec![false; observations],
        }
    }

    /// Forgets every cached row (after an update or a change of beta).
    pub fn invalidate(&mut self, beta: f64) {
        self.beta = beta;
        self.valid.iter_mut().for_each(|v| *v = false);
    }

    /// Forgets the cached rows of these observations only (the parameters of no other
    /// observation changed, beta stays).
    pub fn invalidate_rows(&mut self, observations: &[u32]) {
        for &o in observations {
            if let Some(v) = self.valid.get_mut(o as usize) {
                *v = false;
            }
        }
    }

    pub fn beta(&self) -> f64 {
        self.beta
    }

    /// Computes and caches observation `o`'s row if it is not cached.
    #[inline]
    fn ensure_row(&mut self, policy: &dyn Policy, o: u32) {
        if !self.valid[o as usize] {
            let a = self.actions;
            let row = o as usize * a;
            let probs = &mut self.probs[row..row + a];
            policy.probabilities(o, self.beta, probs);
            let mut acc = 0.0;
            for (c, p) in self.cdf[row..row + a].iter_mut().zip(probs.iter()) {
                acc += *p;
                *c = acc;
            }
            self.valid[o as usize] = true;
        }
    }

    /// pi(. | o) at the sampler's beta under `policy` (cached; exactly what
    /// `policy.probabilities(o, beta, ..)` computes).
    #[inline]
    pub fn probabilities(&mut self, policy: &dyn Policy, o: u32) -> &[f64] {
        self.ensure_row(policy, o);
        let row = o as usize * self.actions;
        &self.probs[row..row + self.actions]
    }

    /// An action for observation `o` drawn from `policy` with one 53-bit uniform draw.
    #[inline]
    pub fn sample<R: RngCore + ?Sized>(
        &mut self,
        policy: &dyn Policy,
        o: u32,
        rng: &mut R,
    ) -> usize {
        self.sample_at(policy, o, shared::rng::unit(rng))
    }

    /// The action [`Sampler::sample`] draws for observation `o` when its uniform draw is
    /// `u` (in [0, 1)): the same action for the same `u`, whichever observation it is
    /// applied to (a synchronous round's plans choose under several views with the round's
    /// draw).
    #[inline]
    pub fn sample_at(&mut self, policy: &dyn Policy, o: u32, u: f64) -> usize {
        self.ensure_row(policy, o);
        let a = self.actions;
        let row = o as usize * a;
        let cdf = &self.cdf[row..row + a];
        let u = u * cdf[a - 1];
        // The first k with u < cdf[k]: since the sums never decrease, the number of k with
        // cdf[k] <= u (counted without branches), or the last action if u reaches them all.
        let below: usize = cdf.iter().map(|&c| usize::from(c <= u)).sum();
        below.min(a - 1)
    }

    /// [`Sampler::sample_at`] for observation `o` at each draw of `draws`, in order, the
    /// actions appended to `out` (a planned round's table: one row, many draws).
    pub fn sample_row_at(&mut self, policy: &dyn Policy, o: u32, draws: &[f64], out: &mut Vec<u8>) {
        self.ensure_row(policy, o);
        let a = self.actions;
        let row = o as usize * a;
        let cdf = &self.cdf[row..row + a];
        let total = cdf[a - 1];
        out.extend(draws.iter().map(|&u| {
            let u = u * total;
            let below: usize = cdf.iter().map(|&c| usize::from(c <= u)).sum();
            // An action set has at most 11 actions.
            below.min(a - 1) as u8
        }));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_row_of_draws_is_each_draw_sampled() {
        let mut p = TablePolicy::zeros(ObservationModel::Moore2, 9);
        for (k, th) in p.theta.iter_mut().enumerate() {
            *th = ((k * 31) % 7) as f64 / 3.0 - 1.0;
        }
        let mut s = Sampler::new(256, 9, 1.3);
        let mut r = stream(4, Stream::Module(1));
        let draws: Vec<f64> = (0..500).map(|_| shared::rng::unit(&mut r)).collect();
        for o in [0, 17, 255] {
            let mut row = vec![7];
            s.sample_row_at(&p, o, &draws, &mut row);
            let each: Vec<u8> = std::iter::once(7)
                .chain(draws.iter().map(|&u| s.sample_at(&p, o, u) as u8))
                .collect();
            assert_eq!(row, each, "observation {o}");
        }
    }
    use crate::policy::TablePolicy;
    use shared::rng::{stream, Stream};
    use shared::ObservationModel;

    #[test]
    fn frequencies_follow_the_probabilities() {
        let mut p = TablePolicy::zeros(ObservationModel::VonNeumann, 9);
        p.theta[3 * 9 + 2] = 2.0; // obs 3 prefers E
        let mut s = Sampler::new(16, 9, 1.0);
        let mut r = stream(1, Stream::Module(0));
        let mut hist = [0u32; 9];
        let n = 100_000;
        for _ in 0..n {
            hist[s.sample(&p, 3, &mut r)] += 1;
        }
        let mut pi = vec![0.0; 9];
        p.probabilities(3, 1.0, &mut pi);
        for k in 0..9 {
            let f = f64::from(hist[k]) / f64::from(n);
            assert!((f - pi[k]).abs() < 0.01, "action {k}: {f} vs {}", pi[k]);
        }
    }
}
