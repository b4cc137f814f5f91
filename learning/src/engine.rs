//! The in-process engine: all modules of a robot in one process, the world's rules and
//! the modules' learners run directly, with randomness split exactly as the swarm splits
//! it (one stream per module for its actions, one for the world), so that the swarm in
//! synchronous mode reproduces the engine's results bit for bit.

use agent::{AnyPolicy, Learner, SparseCounts};
use serde::Serialize;
use shared::config::{Execution, Learning, RunConfig};
use shared::rng::{self, Pcg64Mcg, Stream};
use world::episode::{EpisodeCore, Rules};
use world::Lattice;

/// What one episode did: the engine's row of a trace's `curve.csv` (only values the seed
/// determines; the run's `curve.csv` adds its `event`, [`crate::output::CurveLine`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct EpisodeResult {
    pub episode: u32,
    pub modules: u32,
    #[serde(serialize_with = "crate::table::shortest")]
    pub reward: f64,
    /// Actions that moved a module.
    pub moves: u64,
    /// Move actions that failed (NOP is neither).
    pub failed: u64,
}

#[derive(Debug, thiserror::Error)]
pub enum EngineError {
    #[error(transparent)]
    Robot(#[from] world::format::RobotError),
    #[error(transparent)]
    Policy(#[from] agent::init::InitError),
}

/// Generator states that do not fit the engine ([`Engine::set_rng_states`]).
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum RngStateError {
    #[error("{have} module generator states for {modules} modules")]
    Count { have: usize, modules: usize },
    #[error("a module generator state does not decode")]
    Module,
    #[error("the world generator state does not decode")]
    World,
}

pub use agent::init::initial_policy;

/// One module's turn of a synchronous episode as the engine played it (see
/// [`Engine::run_episode_traced`]): what it observed just before its turn, the action its
/// learner chose (an index into the run's action set) and whether it moved.
/// A row of a trace's `trace.csv`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct TurnRecord {
    pub episode: u32,
    /// The round (0-based).
    pub round: u32,
    pub module: u32,
    pub observation: u32,
    pub action: usize,
    #[serde(serialize_with = "crate::table::digit")]
    pub moved: bool,
}

/// A learning run in one process: the world's episode core (the same one the
/// world-server plays) with the modules' learners choosing the actions.
pub struct Engine {
    pub cfg: RunConfig,
    core: EpisodeCore,
    /// One learner (pooled) or one per module (independent).
    pub learners: Vec<Learner>,
    module_rngs: Vec<Pcg64Mcg>,
    /// Episodes run so far (the next episode's index).
    pub episode: u32,
    /// Beta's schedule runs over `schedule_episodes` episodes from episode
    /// `schedule_origin` (0 and the run's episodes, unless an IGAPS stage restarts it).
    schedule_origin: u32,
    schedule_episodes: u32,
    /// A reward that is not the robot's alone (`cfg.reward`), or `None`: GAPS's update.
    shaping: Option<crate::reward::Shaping>,
    /// Learning by agreement: the messages the modules sent to each other in the last
    /// episode (one per neighbour and round).
    pub agreement_messages: u64,
    /// ... and in every episode this engine ran.
    pub agreement_messages_total: u64,
}

impl Engine {
    /// An engine for `cfg` starting from `policy` on the robot `initial`.
    pub fn with_policy(cfg: &RunConfig, initial: Lattice, policy: AnyPolicy) -> Engine {
        let n = initial.module_count() as u32;
        let beta = cfg.beta.at(0, cfg.episodes);
        let count = match cfg.learning {
            Learning::Pooled => 1,
            Learning::Independent | Learning::Agreement => n as usize,
        };
        let p = policy.as_dyn();
        let shaping = crate::reward::Shaping::of(
            cfg.reward,
            count == 1,
            n as usize,
            p.observation().count(),
            p.actions(),
        );
        let learners = (0..count)
            .map(|_| Learner::new(policy.clone(), cfg.alpha, beta))
            .collect();
        Engine {
            cfg: cfg.clone(),
            core: EpisodeCore::new(Rules::of(cfg), initial, cfg.seed),
            learners,
            module_rngs: (0..n)
                .map(|i| rng::stream(cfg.seed, Stream::Module(i)))
                .collect(),
            episode: 0,
            schedule_origin: 0,
            schedule_episodes: cfg.episodes,
            shaping,
            agreement_messages: 0,
            agreement_messages_total: 0,
        }
    }

    /// An engine for `cfg` from its own robot and initial policy.
    pub fn new(cfg: &RunConfig) -> Result<Engine, EngineError> {
        let initial = world::format::initial_lattice(&cfg.robot)?;
        let policy = initial_policy(cfg)?;
        Ok(Engine::with_policy(cfg, initial, policy))
    }

    pub fn modules(&self) -> u32 {
        self.core.modules()
    }

    /// The lattice now.
    pub fn lattice(&self) -> &Lattice {
        self.core.lattice()
    }

    /// The learner of module `id`.
    #[inline]
    fn learner_index(&self, id: u32) -> usize {
        if self.learners.len() == 1 {
            0
        } else {
            id as usize
        }
    }

    /// The temperature of episode `e`.
    pub fn beta_at(&self, e: u32) -> f64 {
        self.cfg.beta.at(
            e.saturating_sub(self.schedule_origin),
            self.schedule_episodes,
        )
    }

    /// Beta's schedule from now on: over `episodes` episodes from episode `origin` (an
    /// IGAPS stage that restarts the temperature).
    pub fn restart_schedule(&mut self, origin: u32, episodes: u32) {
        self.schedule_origin = origin;
        self.schedule_episodes = episodes;
    }

    /// Runs one episode from the initial configuration and applies the learners' update.
    pub fn run_episode(&mut self) -> EpisodeResult {
        self.run_episode_traced(|_| {})
    }

    /// [`Engine::run_episode`], calling `on_turn` after each module's turn of a synchronous
    /// episode, in the world's turn order (an asynchronous episode has no rounds: nothing
    /// is reported).
    pub fn run_episode_traced(&mut self, mut on_turn: impl FnMut(&TurnRecord)) -> EpisodeResult {
        let beta = self.beta_at(self.episode);
        for l in &mut self.learners {
            l.begin_episode(beta);
        }
        if let Some(mc) = self.shaping.as_mut().and_then(|s| s.module_counts.as_mut()) {
            mc.clear();
        }
        match self.cfg.execution {
            Execution::Sync => self.run_sync(&mut on_turn),
            Execution::Async => self.run_async(),
        }
        let tally = self.core.tally();
        let result = EpisodeResult {
            episode: self.episode,
            modules: self.modules(),
            reward: self.core.reward(),
            moves: tally.moves,
            failed: tally.failed,
        };
        self.update(result.reward);
        self.episode += 1;
        result
    }

    /// One synchronous round: in the world's turn order each module observes, its learner
    /// chooses, the world applies; `on_turn` hears of each turn.
    #[inline]
    fn round(&mut self, on_turn: &mut impl FnMut(&TurnRecord)) {
        let (learners, rngs) = (&mut self.learners, &mut self.module_rngs);
        let mut per_module = self.shaping.as_mut().and_then(|s| s.module_counts.as_mut());
        let pooled = learners.len() == 1;
        let episode = self.episode;
        self.core.play_round(|core, id| {
            let o = core.observe(id);
            let li = if pooled { 0 } else { id as usize };
            let a = learners[li].act(o, &mut rngs[id as usize]);
            if let Some(mc) = per_module.as_mut() {
                mc.record(id, o, a);
            }
            let moved = core.apply(id, a);
            on_turn(&TurnRecord {
                episode,
                round: core.rounds() - 1,
                module: id,
                observation: o,
                action: a,
                moved,
            });
        });
    }

    /// One synchronous episode: T rounds, each in a fresh random turn order from the
    /// world's stream, each module observing just before its turn.
    fn run_sync(&mut self, on_turn: &mut impl FnMut(&TurnRecord)) {
        self.core.begin();
        for _ in 0..self.cfg.steps {
            self.round(on_turn);
        }
    }

    /// One asynchronous episode (model.md section 4), simulated: every module runs on its
    /// own clock with exponential waiting times (mean `async.period`), observes the lattice,
    /// and acts `async.observation_delay` later on that (possibly stale) observation; the
    /// world applies each action atomically when it comes. The episode ends when every
    /// module has taken T actions. Clocks draw from the world's stream, actions from each
    /// module's own, so a seed fixes the episode.
    fn run_async(&mut self) {
        use std::cmp::Reverse;
        use std::collections::BinaryHeap;
        self.core.begin_async();
        let n = self.modules();
        let clocks = self.cfg.async_clocks();
        let period = clocks.period.max(1e-9);
        let delay = clocks.observation_delay;
        // (time as ordered bits, sequence, module, is_act)
        let mut heap: BinaryHeap<Reverse<(u64, u64, u32, bool)>> =
            BinaryHeap::with_capacity(2 * n as usize);
        let mut seq = 0u64;
        let key = |t: f64| t.to_bits(); // t >= 0: bit order is numeric order
        for id in 0..n {
            let t = rng::exponential(self.core.rng_mut(), period);
            heap.push(Reverse((key(t), seq, id, false)));
            seq += 1;
        }
        let mut seen = vec![0u32; n as usize];
        while let Some(Reverse((tk, _, id, is_act))) = heap.pop() {
            let t = f64::from_bits(tk);
            if !is_act {
                seen[id as usize] = self.core.observe(id);
                heap.push(Reverse((key(t + delay), seq, id, true)));
                seq += 1;
                continue;
            }
            let li = self.learner_index(id);
            let o = seen[id as usize];
            let a = self.learners[li].act(o, &mut self.module_rngs[id as usize]);
            if let Some(mc) = self.shaping.as_mut().and_then(|s| s.module_counts.as_mut()) {
                mc.record(id, o, a);
            }
            self.core.act_async(id, a, true);
            if self.core.owes(id) {
                // A hold action makes the next tick come `hold` periods later.
                let mut next = t;
                for _ in 0..self.cfg.actions.hold(a) {
                    next += rng::exponential(self.core.rng_mut(), period);
                }
                heap.push(Reverse((key(next), seq, id, false)));
                seq += 1;
            }
        }
    }

    /// One synchronous round on the current lattice, without reset or learning (for
    /// debugging, tracing and rendering); returns how many modules moved.
    pub fn step_round_for_debug(&mut self) -> u64 {
        let before = self.core.tally().moves;
        self.round(&mut |_| {});
        self.core.tally().moves - before
    }

    /// The GAPS update at the episode's end: pooled counters summed (here they are already
    /// one learner's), or each module's own; learning by agreement, each living module
    /// from its own estimates after the agreement rounds with its face neighbours.
    fn update(&mut self, reward: f64) {
        if self.cfg.learning == Learning::Agreement {
            self.agreement_messages = crate::agreement::update(
                self.cfg.agreement_spec(),
                self.episode,
                &self.core,
                &mut self.learners,
            );
            self.agreement_messages_total += self.agreement_messages;
            return;
        }
        if let Some(s) = &mut self.shaping {
            s.update(&self.core, &mut self.learners);
            return;
        }
        for l in &mut self.learners {
            let c: SparseCounts = l.episode_counts();
            l.update(&c, reward);
        }
    }

    /// The world's episode core (the final lattice, the inert modules).
    pub fn core(&self) -> &EpisodeCore {
        &self.core
    }

    /// Every random generator's state (for checkpoints): each module's stream by id,
    /// and the world's.
    pub fn rng_states(&self) -> (Vec<Vec<u8>>, Vec<u8>) {
        (
            self.module_rngs.iter().map(rng::save_state).collect(),
            rng::save_state(self.core.rng()),
        )
    }

    /// Restores the generators saved by [`Engine::rng_states`].
    pub fn set_rng_states(
        &mut self,
        modules: &[Vec<u8>],
        world: &[u8],
    ) -> Result<(), RngStateError> {
        if modules.len() != self.module_rngs.len() {
            return Err(RngStateError::Count {
                have: modules.len(),
                modules: self.module_rngs.len(),
            });
        }
        let restored: Option<Vec<Pcg64Mcg>> = modules.iter().map(|m| rng::load_state(m)).collect();
        self.module_rngs = restored.ok_or(RngStateError::Module)?;
        self.core
            .set_rng(rng::load_state(world).ok_or(RngStateError::World)?);
        Ok(())
    }

    /// The policy to save: the pooled one, or module `id`'s.
    pub fn policy_of(&self, id: u32) -> &AnyPolicy {
        &self.learners[self.learner_index(id)].policy
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared::config::Algorithm;
    use world::episode::Turn;

    fn cfg(algorithm: Algorithm, modules: u32, episodes: u32, seed: u64) -> RunConfig {
        let mut c = RunConfig::default();
        c.algorithm = algorithm;
        c.robot.modules = Some(modules);
        c.episodes = episodes;
        c.seed = seed;
        c
    }

    fn run(c: &RunConfig) -> Vec<EpisodeResult> {
        let mut e = Engine::new(c).expect("engine");
        (0..c.episodes).map(|_| e.run_episode()).collect()
    }

    #[test]
    fn same_seed_same_curve_other_seed_other_curve() {
        let c = cfg(Algorithm::Gaps, 6, 30, 11);
        assert_eq!(run(&c), run(&c));
        let mut d = c.clone();
        d.seed = 12;
        assert_ne!(run(&c), run(&d));
    }

    #[test]
    fn handcoded_policy_moves_east() {
        for n in [4, 6, 9, 20] {
            let r = run(&cfg(Algorithm::Handcoded, n, 5, 3));
            let mean = r.iter().map(|e| e.reward).sum::<f64>() / r.len() as f64;
            assert!(mean > 2.0, "{n} modules: mean reward {mean}");
        }
    }

    #[test]
    fn pooled_gaps_learns_on_six_modules() {
        let r = run(&cfg(Algorithm::Gaps, 6, 1500, 5));
        let first: f64 = r[..100].iter().map(|e| e.reward).sum::<f64>() / 100.0;
        let last: f64 = r[r.len() - 100..].iter().map(|e| e.reward).sum::<f64>() / 100.0;
        assert!(last > first + 3.0, "first {first}, last {last}");
    }

    #[test]
    fn async_engine_is_deterministic_and_learns() {
        let mut c = cfg(Algorithm::Gaps, 6, 1500, 8);
        c.execution = Execution::Async;
        c.async_spec = Some(Default::default());
        let a = run(&c);
        assert_eq!(a, run(&c), "same seed, same asynchronous episodes");
        let mut d = c.clone();
        d.seed = 9;
        assert_ne!(a, run(&d));
        let first: f64 = a[..100].iter().map(|e| e.reward).sum::<f64>() / 100.0;
        let last: f64 = a[a.len() - 100..].iter().map(|e| e.reward).sum::<f64>() / 100.0;
        assert!(last > first + 2.0, "first {first}, last {last}");
        // Every module takes exactly T actions: moves + failed + NOPs = n * T.
        assert!(a.iter().all(|e| e.moves + e.failed <= 6 * 50));
    }

    /// The synchronous episode stepped from outside one module turn at a time (as an AEC
    /// environment would: the module to act, its observation, its action, the round's
    /// end) is the engine's episode.
    #[test]
    fn an_episode_stepped_turn_by_turn_from_outside_is_the_engines() {
        let c = cfg(Algorithm::Gaps, 6, 5, 4);
        let mut e = Engine::new(&c).expect("engine");
        let initial = world::format::initial_lattice(&c.robot).expect("robot");
        let mut core = EpisodeCore::new(Rules::of(&c), initial, c.seed);
        let mut learner = Learner::new(initial_policy(&c).expect("policy"), c.alpha, 0.5);
        let mut rngs: Vec<Pcg64Mcg> = (0..6)
            .map(|i| rng::stream(c.seed, Stream::Module(i)))
            .collect();
        for episode in 0..5 {
            let want = e.run_episode();
            learner.begin_episode(c.beta.at(episode, c.episodes));
            core.begin();
            let mut rounds = 0;
            loop {
                match core.next_turn() {
                    Turn::Act { module, step } => {
                        assert_eq!(step, rounds);
                        let o = core.observe(module);
                        let a = learner.act(o, &mut rngs[module as usize]);
                        core.apply(module, a);
                    }
                    Turn::RoundEnd { .. } => rounds += 1,
                    Turn::EpisodeEnd => break,
                }
            }
            assert_eq!(rounds, c.steps);
            let t = core.tally();
            assert_eq!(
                (core.reward(), t.moves, t.failed),
                (want.reward, want.moves, want.failed)
            );
            assert_eq!(t.requests, 6 * u64::from(c.steps));
            let counts = learner.episode_counts();
            learner.update(&counts, core.reward());
            assert_eq!(
                learner.policy.as_dyn().params(),
                e.policy_of(0).as_dyn().params()
            );
        }
    }

    #[test]
    fn independent_learning_keeps_separate_policies() {
        let mut c = cfg(Algorithm::Gaps, 4, 20, 2);
        c.learning = Learning::Independent;
        let mut e = Engine::new(&c).expect("engine");
        for _ in 0..20 {
            e.run_episode();
        }
        assert_eq!(e.learners.len(), 4);
        assert_ne!(
            e.policy_of(0).as_dyn().params(),
            e.policy_of(1).as_dyn().params()
        );
    }
}
