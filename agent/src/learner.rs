//! A module's learner: its policy, the action sampler, and the episode's counters.

use crate::counts::{Counts, SparseCounts};
use crate::policy::AnyPolicy;
use crate::sampler::Sampler;
use rand_core::RngCore;
use shared::policy_file::{PolicyFile, PolicyFileError};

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

    /// The action for observation `o` at uniform draw `u` (see [`Sampler::sample_at`]),
    /// not counted: a round's planned choice may be chosen again under a new view before
    /// it counts ([`Learner::record`]). `act` is `record(o, choose(o, unit(rng)))`.
    #[inline]
    pub fn choose(&mut self, o: u32, u: f64) -> usize {
        self.sampler.sample_at(self.policy.as_dyn(), o, u)
    }

    /// [`Learner::choose`] for observation `o` at every draw of `draws`, appended to `out`.
    pub fn choose_all(&mut self, o: u32, draws: &[f64], out: &mut Vec<u8>) {
        self.sampler
            .sample_row_at(self.policy.as_dyn(), o, draws, out)
    }

    /// Counts one step: action `a` taken after observation `o`.
    #[inline]
    pub fn record(&mut self, o: u32, a: usize) {
        self.counts.record(o, a);
    }

    /// Takes the policy of policy file bytes (a checkpoint's, or one handed over) in place
    /// of its own; refuses bytes that do not decode or a policy of another shape. `name`
    /// names the policy in errors.
    pub fn restore_policy(&mut self, bytes: &[u8], name: &str) -> Result<(), PolicyFileError> {
        let f = PolicyFile::from_bytes(bytes, name)?;
        let p = self.policy.as_dyn();
        f.expect_shape(p.observation(), p.actions() as u16, name)?;
        self.policy = AnyPolicy::from_file(&f, name)?;
        let beta = self.sampler.beta();
        self.sampler.invalidate(beta);
        Ok(())
    }

    /// A cheap fingerprint of the parameters: pooled learners that must stay identical
    /// compare it (only among the agents of one run: it is neither stored nor sent
    /// beyond the coordinator, so its value may change between versions).
    ///
    /// FNV-1a's step, `h = (h ^ word) * prime`, taken per 64-bit word (each parameter's
    /// bits) instead of per byte, over four interleaved lanes (parameter `i` goes to lane
    /// `i % 4`) so that the multiplications do not wait on each other, the lanes then
    /// folded in order, then the count. Each step is a bijection of `h` for a given word
    /// and of the word for a given `h` (the prime is odd), so two parameter vectors of
    /// the same length that differ in one parameter always give different checksums.
    pub fn checksum(&self) -> u64 {
        checksum_of(self.policy.as_dyn().params())
    }

    /// This episode's counters in canonical form.
    pub fn episode_counts(&self) -> SparseCounts {
        self.counts.to_sparse()
    }

    /// The GAPS update at the end of an episode with reward `reward`, from `counts`
    /// (this learner's own, or the pooled sum), at the episode's beta. A fixed policy
    /// (the hand-coded one) does not learn: nothing changes, not even the sampler's cache.
    pub fn update(&mut self, counts: &SparseCounts, reward: f64) {
        if matches!(self.policy, AnyPolicy::Fixed(_)) {
            return;
        }
        let beta = self.sampler.beta();
        let scale = self.alpha * reward;
        if scale == 0.0 {
            return;
        }
        match &mut self.policy {
            AnyPolicy::Table(t) => {
                // TablePolicy::gaps_step, with pi(. | o) taken from the sampler's cache
                // (the very numbers gaps_step would compute: same parameters, same beta,
                // same function), so each row's softmax runs once per episode. A row's
                // step depends on and changes only that row, so the other cached rows stay
                // exact.
                let a = t.actions;
                for (o, row) in counts.rows() {
                    let pi = self.sampler.probabilities(&*t, o);
                    let n_o: u32 = row.iter().sum();
                    let th = &mut t.theta[o as usize * a..(o as usize + 1) * a];
                    for k in 0..a {
                        th[k] += scale * (f64::from(row[k]) - pi[k] * f64::from(n_o));
                    }
                }
                self.sampler.invalidate_rows(&counts.obs);
            }
            p => {
                p.as_dyn_mut().gaps_step(counts, beta, scale);
                self.sampler.invalidate(beta);
            }
        }
    }
}

/// [`Learner::checksum`] of `params`.
fn checksum_of(params: &[f64]) -> u64 {
    const BASIS: u64 = 0xcbf2_9ce4_8422_2325;
    const PRIME: u64 = 0x0000_0100_0000_01b3;
    let step = |h: u64, w: u64| (h ^ w).wrapping_mul(PRIME);
    let mut lanes = [BASIS; 4];
    let mut quads = params.chunks_exact(4);
    for q in &mut quads {
        for (h, p) in lanes.iter_mut().zip(q) {
            *h = step(*h, p.to_bits());
        }
    }
    for (h, p) in lanes.iter_mut().zip(quads.remainder()) {
        *h = step(*h, p.to_bits());
    }
    let h = lanes.into_iter().fold(BASIS, step);
    step(h, params.len() as u64)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::counts::Counts;
    use crate::policy::{Policy, TablePolicy};
    use shared::rng::{stream, Stream};
    use shared::ObservationModel;

    /// The learner's table update (with cached probabilities, partial invalidation) gives
    /// bit for bit the parameters of `TablePolicy::gaps_step` with a fresh cache.
    /// `choose` with the stream's next uniform and `record` are `act`, draw for draw.
    #[test]
    fn choose_and_record_are_act() {
        let policy = || {
            let mut t = TablePolicy::zeros(ObservationModel::Moore2, 9);
            for (k, th) in t.theta.iter_mut().enumerate() {
                *th = ((k * 37) % 11) as f64 / 5.0 - 1.0;
            }
            AnyPolicy::Table(t)
        };
        let (mut a, mut b) = (
            Learner::new(policy(), 0.03, 0.7),
            Learner::new(policy(), 0.03, 0.7),
        );
        let (mut ra, mut rb) = (stream(5, Stream::Module(2)), stream(5, Stream::Module(2)));
        for k in 0..2000u32 {
            let o = (k * 97) % 256;
            let x = a.act(o, &mut ra);
            let u = shared::rng::unit(&mut rb);
            // a choice for another view first, then the real one with the same draw
            let _ = b.choose((o + 1) % 256, u);
            let y = b.choose(o, u);
            b.record(o, y);
            assert_eq!(x, y, "step {k}");
        }
        assert_eq!(a.episode_counts(), b.episode_counts());
    }

    #[test]
    fn table_update_equals_gaps_step_bit_for_bit() {
        let mut reference = TablePolicy::zeros(ObservationModel::Moore2, 9);
        let mut learner = Learner::new(AnyPolicy::Table(reference.clone()), 0.03, 0.7);
        let mut r = stream(3, Stream::Module(0));
        let mut other = stream(4, Stream::Module(1));
        for episode in 0..200 {
            learner.begin_episode(0.7);
            for _ in 0..300 {
                let o = shared::rng::below(&mut r, 40) * 5;
                learner.act(o, &mut r);
            }
            let mut c = learner.episode_counts();
            if episode % 3 == 0 {
                // pooled: rows this learner never sampled
                let mut extra = Counts::new(256, 9);
                extra.record(255 - shared::rng::below(&mut other, 10), 4);
                c = SparseCounts::sum([&c, &extra.to_sparse()], 256, 9);
            }
            let reward = shared::rng::unit(&mut r) * 4.0 - 1.0;
            reference.gaps_step(&c, 0.7, 0.03 * reward);
            learner.update(&c, reward);
            let got = learner.policy.as_dyn().params();
            assert!(
                got.iter()
                    .zip(reference.params())
                    .all(|(a, b)| a.to_bits() == b.to_bits()),
                "episode {episode}"
            );
        }
    }

    /// The checksum tells parameters apart that differ in one parameter by one ulp (in
    /// every position: each lane and the remainder), and is equal for equal parameters.
    #[test]
    fn checksum_sees_one_ulp_and_equal_parameters_agree() {
        let mut r = stream(5, Stream::Module(0));
        for len in [0usize, 1, 3, 4, 5, 9, 2304] {
            let params: Vec<f64> = (0..len)
                .map(|_| shared::rng::unit(&mut r) * 2.0 - 1.0)
                .collect();
            let base = checksum_of(&params);
            assert_eq!(base, checksum_of(&params.clone()), "len {len}");
            for i in 0..len {
                for bump in [1i64, -1] {
                    let mut q = params.clone();
                    q[i] = f64::from_bits((q[i].to_bits() as i64 + bump) as u64);
                    assert_ne!(
                        checksum_of(&q),
                        base,
                        "len {len}, parameter {i}, {bump} ulp"
                    );
                }
            }
        }
        // Two learners of equal parameters agree; one ulp in one of them is seen.
        let t = TablePolicy::zeros(ObservationModel::Moore2, 9);
        let a = Learner::new(AnyPolicy::Table(t.clone()), 0.03, 0.7);
        let mut b = Learner::new(AnyPolicy::Table(t), 0.03, 0.7);
        assert_eq!(a.checksum(), b.checksum());
        b.policy.as_dyn_mut().params_mut()[17] = f64::from_bits(1);
        assert_ne!(a.checksum(), b.checksum());
        // The count is part of it: a trailing zero is not the same as none.
        assert_ne!(checksum_of(&[1.0]), checksum_of(&[1.0, 0.0]));
    }
}
