//! Drawing actions fast: a cache of each observation's cumulative probabilities, valid
//! while the parameters and beta stay the same (all of an episode).

use crate::policy::Policy;
use rand_core::RngCore;

#[derive(Clone, Debug)]
pub struct Sampler {
    actions: usize,
    beta: f64,
    cdf: Vec<f64>,
    valid: Vec<bool>,
    scratch: Vec<f64>,
}

impl Sampler {
    pub fn new(observations: usize, actions: usize, beta: f64) -> Sampler {
        Sampler {
            actions,
            beta,
            cdf: vec![0.0; observations * actions],
            valid: vec![false; observations],
            scratch: vec![0.0; actions],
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

    /// An action for observation `o` drawn from `policy` with one 53-bit uniform draw.
    #[inline]
    pub fn sample<R: RngCore + ?Sized>(
        &mut self,
        policy: &dyn Policy,
        o: u32,
        rng: &mut R,
    ) -> usize {
        let a = self.actions;
        let row = o as usize * a;
        if !self.valid[o as usize] {
            policy.probabilities(o, self.beta, &mut self.scratch);
            let mut acc = 0.0;
            for k in 0..a {
                acc += self.scratch[k];
                self.cdf[row + k] = acc;
            }
            self.valid[o as usize] = true;
        }
        let u = shared::rng::unit(rng) * self.cdf[row + a - 1];
        let cdf = &self.cdf[row..row + a];
        cdf.iter().position(|&c| u < c).unwrap_or(a - 1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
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
