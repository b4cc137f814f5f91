//! The reward a module learns from, when it is not the robot's alone (issue 24's
//! remedies, docs/MODEL.md "Local rewards and a reward baseline"): each module's own
//! displacement or its neighbourhood's (`reward.signal`), and a running-mean baseline
//! subtracted from it (`reward.baseline`). The robot's reward without a baseline (the
//! default) never comes here: the engine's update is then exactly GAPS's.

use agent::{Counts, Learner, SparseCounts};
use shared::config::{RewardSignal, RewardSpec};
use world::episode::EpisodeCore;

/// The running mean `b` subtracted from a reward (one per module under a local signal,
/// one for the robot otherwise).
#[derive(Clone, Debug, PartialEq)]
pub struct Baseline {
    step: f64,
    means: Vec<f64>,
}

impl Baseline {
    pub fn new(step: f64, count: usize) -> Baseline {
        Baseline {
            step,
            means: vec![0.0; count],
        }
    }

    /// `r - b_k` with the mean from before this episode, then `b_k += step * (r - b_k)`.
    /// With a step of 0, `r` itself.
    pub fn advantage(&mut self, k: usize, r: f64) -> f64 {
        if self.step == 0.0 {
            return r;
        }
        let b = &mut self.means[k];
        let adv = r - *b;
        *b += self.step * adv;
        adv
    }

    pub fn means(&self) -> &[f64] {
        &self.means
    }
}

/// Each module's reward of the episode just played under `signal` (index = module id):
/// the robot's for every module, the module's own eastward displacement, or the mean
/// displacement of the module and its living face neighbours in the final lattice. An
/// inert module gets 0 under a local signal (it did not move and learns nothing).
pub fn module_rewards(core: &EpisodeCore, signal: RewardSignal) -> Vec<f64> {
    let n = core.modules() as usize;
    if signal == RewardSignal::Robot {
        return vec![core.reward(); n];
    }
    let contacts = world::contact::contacts(core);
    let mut own = vec![0.0; n];
    for c in &contacts {
        own[c.module as usize] = c.displacement as f64;
    }
    if signal == RewardSignal::Own {
        return own;
    }
    let mut r = vec![0.0; n];
    for c in &contacts {
        let sum: f64 = c.neighbours.iter().map(|&j| own[j as usize]).sum();
        r[c.module as usize] = (own[c.module as usize] + sum) / (1 + c.neighbours.len()) as f64;
    }
    r
}

/// Per-module counters for a pooled learner under a local signal: the pooled update is
/// then `theta += alpha * sum_i r_i (N_i(o,a) - pi(a|o) N_i(o))`, one step from the
/// parameters before it.
#[derive(Clone, Debug)]
pub struct ModuleCounts {
    counts: Vec<Counts>,
    observations: usize,
    actions: usize,
}

impl ModuleCounts {
    pub fn new(modules: usize, observations: usize, actions: usize) -> ModuleCounts {
        ModuleCounts {
            counts: (0..modules)
                .map(|_| Counts::new(observations, actions))
                .collect(),
            observations,
            actions,
        }
    }

    #[inline]
    pub fn record(&mut self, id: u32, o: u32, a: usize) {
        self.counts[id as usize].record(o, a);
    }

    pub fn clear(&mut self) {
        for c in &mut self.counts {
            c.clear();
        }
    }

    /// The pooled step with module `i`'s counters weighted by `weights[i]`.
    pub fn update(&self, learner: &mut Learner, weights: &[f64]) {
        let a = self.actions;
        let mut dense = vec![0.0; self.observations * a];
        let mut seen = vec![false; self.observations];
        for (c, &w) in self.counts.iter().zip(weights) {
            let s: SparseCounts = c.to_sparse();
            for (o, row) in s.rows() {
                seen[o as usize] = true;
                let d = &mut dense[o as usize * a..(o as usize + 1) * a];
                for (x, &n) in d.iter_mut().zip(row) {
                    *x += w * f64::from(n);
                }
            }
        }
        let obs: Vec<u32> = (0..self.observations as u32)
            .filter(|&o| seen[o as usize])
            .collect();
        let rows: Vec<f64> = obs
            .iter()
            .flat_map(|&o| dense[o as usize * a..(o as usize + 1) * a].iter().copied())
            .collect();
        agent::agreement::update_real(learner, &obs, &rows, 1.0);
    }
}

/// What the engine keeps for a reward that is not the robot's alone.
#[derive(Clone, Debug)]
pub struct Shaping {
    pub spec: RewardSpec,
    pub baseline: Baseline,
    /// Pooled learning under a local signal: each module's counters.
    pub module_counts: Option<ModuleCounts>,
}

impl Shaping {
    /// `None` for the robot's reward without a baseline (GAPS's own update).
    pub fn of(
        spec: RewardSpec,
        pooled: bool,
        modules: usize,
        observations: usize,
        actions: usize,
    ) -> Option<Shaping> {
        if spec.is_default() {
            return None;
        }
        let local = spec.signal != RewardSignal::Robot;
        Some(Shaping {
            spec,
            baseline: Baseline::new(spec.baseline, if local { modules } else { 1 }),
            module_counts: (pooled && local)
                .then(|| ModuleCounts::new(modules, observations, actions)),
        })
    }

    /// The update of the episode just played on `core`: pooled (`learners` has one) or
    /// one learner per module.
    pub fn update(&mut self, core: &EpisodeCore, learners: &mut [Learner]) {
        if self.spec.signal == RewardSignal::Robot {
            let adv = self.baseline.advantage(0, core.reward());
            for l in learners.iter_mut() {
                let c = l.episode_counts();
                l.update(&c, adv);
            }
            return;
        }
        let adv: Vec<f64> = module_rewards(core, self.spec.signal)
            .iter()
            .enumerate()
            .map(|(i, &ri)| self.baseline.advantage(i, ri))
            .collect();
        match &self.module_counts {
            Some(mc) => mc.update(&mut learners[0], &adv),
            None => {
                for (l, &a) in learners.iter_mut().zip(&adv) {
                    let c = l.episode_counts();
                    l.update(&c, a);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::Engine;
    use shared::config::RunConfig;

    fn cfg(signal: RewardSignal, baseline: f64, learning: shared::config::Learning) -> RunConfig {
        let mut c = RunConfig::default();
        c.robot.modules = Some(12);
        c.episodes = 40;
        c.seed = 9;
        c.learning = learning;
        c.reward = RewardSpec { signal, baseline };
        c
    }

    /// The per-module counters weighted all by the robot's reward give the pooled GAPS
    /// step (to rounding: the sum is taken in another order).
    #[test]
    fn equal_weights_are_the_pooled_step() {
        let mut e = Engine::new(&cfg(
            RewardSignal::Robot,
            0.0,
            shared::config::Learning::Pooled,
        ))
        .expect("engine");
        for _ in 0..5 {
            e.run_episode();
        }
        let policy = e.learners[0].policy.clone();
        let mut mc = ModuleCounts::new(12, 256, 9);
        let mut a = Learner::new(policy.clone(), 0.03, 0.5);
        let mut b = Learner::new(policy, 0.03, 0.5);
        let mut r = shared::rng::stream(3, shared::rng::Stream::Module(0));
        for step in 0..600u32 {
            let id = step % 12;
            let o = shared::rng::below(&mut r, 256);
            let x = a.act(o, &mut r);
            b.record(o, x);
            mc.record(id, o, x);
        }
        let c = a.episode_counts();
        a.update(&c, 2.5);
        mc.update(&mut b, &[2.5; 12]);
        let (pa, pb) = (a.policy.as_dyn().params(), b.policy.as_dyn().params());
        assert!(pa.iter().zip(pb).all(|(x, y)| (x - y).abs() < 1e-12));
        assert!(pa.iter().any(|&x| x != 0.0));
    }

    /// Own rewards add up to the robot's times n; a neighbourhood's reward is the mean of
    /// its members' own; the robot's signal gives every module the robot's reward.
    #[test]
    fn module_rewards_add_up() {
        let mut e = Engine::new(&cfg(
            RewardSignal::Own,
            0.0,
            shared::config::Learning::Pooled,
        ))
        .expect("engine");
        for _ in 0..3 {
            e.run_episode();
        }
        let core = e.core();
        let own = module_rewards(core, RewardSignal::Own);
        let n = own.len() as f64;
        assert!((own.iter().sum::<f64>() / n - core.reward()).abs() < 1e-9);
        assert!(own.iter().any(|&r| r != 0.0));
        let robot = module_rewards(core, RewardSignal::Robot);
        assert!(robot.iter().all(|&r| r == core.reward()));
        let nb = module_rewards(core, RewardSignal::Neighbourhood);
        for c in world::contact::contacts(core) {
            let members: Vec<f64> = std::iter::once(c.module)
                .chain(c.neighbours.iter().copied())
                .map(|j| own[j as usize])
                .collect();
            let mean = members.iter().sum::<f64>() / members.len() as f64;
            assert!((nb[c.module as usize] - mean).abs() < 1e-12);
        }
    }

    /// Every remedy runs in the engine, pooled and independent, synchronous and
    /// asynchronous, and the same seed gives the same curve.
    #[test]
    fn every_remedy_runs_and_reproduces() {
        use shared::config::{Execution, Learning};
        for signal in [
            RewardSignal::Robot,
            RewardSignal::Own,
            RewardSignal::Neighbourhood,
        ] {
            for learning in [Learning::Pooled, Learning::Independent] {
                for execution in [Execution::Sync, Execution::Async] {
                    let mut c = cfg(signal, 0.05, learning);
                    c.execution = execution;
                    let run = || {
                        let mut e = Engine::new(&c).expect("engine");
                        (0..10).map(|_| e.run_episode()).collect::<Vec<_>>()
                    };
                    assert_eq!(run(), run(), "{signal:?} {learning:?} {execution:?}");
                }
            }
        }
    }

    #[test]
    fn the_baseline_is_the_running_mean_before_the_episode() {
        let mut b = Baseline::new(0.5, 1);
        assert_eq!(b.advantage(0, 4.0), 4.0); // b was 0, now 2
        assert_eq!(b.advantage(0, 4.0), 2.0); // b was 2, now 3
        assert_eq!(b.advantage(0, 1.0), -2.0); // b was 3, now 2
        assert_eq!(b.means(), &[2.0]);
        let mut off = Baseline::new(0.0, 1);
        assert_eq!(off.advantage(0, 7.5), 7.5);
    }
}
