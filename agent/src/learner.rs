//! A module's learner: its policy, the action sampler, and the episode's counters.

use crate::counts::{Counts, SparseCounts};
use crate::policy::AnyPolicy;
use crate::sampler::Sampler;
use rand_core::RngCore;

#[derive(Clone, Debug)]
pub struct Learner {
    pub policy: AnyPolicy,
    pub sampler: Sampler,
    pub counts: Counts,
    /// Learning rate alpha.
    pub alpha: f64,
}

impl Learner {
    pub fn new(policy: AnyPolicy, alpha: f64, beta: f64) -> Learner {
        let p = policy.as_dyn();
        let (o, a) = (p.observation().count(), p.actions());
        Learner {
            sampler: Sampler::new(o, a, beta),
            counts: Counts::new(o, a),
            policy,
            alpha,
        }
    }

    /// Starts an episode at temperature `beta`: the counters restart from zero.
    pub fn begin_episode(&mut self, beta: f64) {
        if beta != self.sampler.beta() {
            self.sampler.invalidate(beta);
        }
        self.counts.clear();
    }

    /// Chooses an action for observation `o` with `rng` and counts the step.
    #[inline]
    pub fn act<R: RngCore + ?Sized>(&mut self, o: u32, rng: &mut R) -> usize {
        let a = self.sampler.sample(self.policy.as_dyn(), o, rng);
        self.counts.record(o, a);
        a
    }

    /// This episode's counters in canonical form.
    pub fn episode_counts(&self) -> SparseCounts {
        self.counts.to_sparse()
    }

    /// The GAPS update at the end of an episode with reward `reward`, from `counts`
    /// (this learner's own, or the pooled sum), at the episode's beta.
    pub fn update(&mut self, counts: &SparseCounts, reward: f64) {
        let beta = self.sampler.beta();
        let scale = self.alpha * reward;
        if scale != 0.0 {
            self.policy.as_dyn_mut().gaps_step(counts, beta, scale);
            match self.policy {
                // A table's step changes only the rows of the observations counted: the
                // other cached rows stay exact.
                AnyPolicy::Table(_) => self.sampler.invalidate_rows(&counts.obs),
                _ => self.sampler.invalidate(beta),
            }
        }
    }
}
