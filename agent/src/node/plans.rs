//! The agent's side of planned synchronous rounds (`world::server::RoundProtocol::Plans`):
//! told what the module sees from a round on (`Look`), the agent draws the uniforms of the
//! rounds to come (one per round, in round order, as the turn-by-turn protocol draws them
//! at each turn) and answers with the action of each round under that view (`Plan`). The
//! world takes a round's action at the module's turn if the module still sees the same,
//! and looks again otherwise: the agent then chooses again for the rounds from there with
//! the draws it already made. The episode's counters are each round's final choice, so
//! the stream, the choices and the counters are the turn-by-turn protocol's.

use super::{Agent, AgentError};
use shared::messages::agent_to_world::{AgentToWorld, Plan};
use shared::messages::PLAN_ROUNDS;
use shared::transport::{Peer, Transport};

/// The episode's draws and choices so far.
#[derive(Clone, Debug, Default)]
pub(super) struct Plans {
    /// The uniform draw of each round drawn so far.
    draws: Vec<f64>,
    /// Each planned round's (observation, action); `None`: a round without a turn.
    chosen: Vec<Option<(u32, u8)>>,
}

impl<T: Transport> Agent<T> {
    /// From round `step` of `episode` on the module sees `observation`: the plan of the
    /// rounds to come, drawn and chosen, to the world.
    pub(super) fn on_look(
        &mut self,
        episode: u32,
        step: u32,
        observation: u32,
        beta: f64,
    ) -> Result<(), AgentError> {
        if self.episode != Some(episode) {
            self.plans = Plans::default();
            self.learner.begin_episode(beta);
            self.episode = Some(episode);
        }
        let steps = self.cfg.steps;
        if step >= steps {
            tracing::warn!(
                module = self.me,
                step,
                "a look past the episode's rounds; ignored"
            );
            return Ok(());
        }
        let end = (step + PLAN_ROUNDS).min(steps) as usize;
        let p = &mut self.plans;
        if p.draws.len() < step as usize {
            // Rounds without a turn (the module was inert): they draw nothing.
            tracing::warn!(module = self.me, step, "a look after rounds without a turn");
            p.draws.resize(step as usize, f64::NAN);
        }
        while p.draws.len() < end {
            p.draws.push(shared::rng::unit(&mut self.rng));
        }
        p.chosen.resize(end.max(p.chosen.len()), None);
        let mut actions = [0u8; PLAN_ROUNDS as usize];
        for (k, r) in (step as usize..end).enumerate() {
            let a = self.learner.choose(observation, p.draws[r]) as u8;
            p.chosen[r] = Some((observation, a));
            actions[k] = a;
        }
        // An action set has at most 11 actions: a plan always packs.
        let plan = Plan::new(&actions[..end - step as usize]).expect("actions below 16");
        let reply = AgentToWorld::Plan {
            module: self.me,
            episode,
            step,
            plan,
        };
        Ok(self.t.send_hot(Peer::World, &reply.encode())?)
    }

    /// Counts each planned round's final choice (before the episode's counters are read).
    pub(super) fn settle_plans(&mut self) {
        for (o, a) in std::mem::take(&mut self.plans.chosen).into_iter().flatten() {
            self.learner.record(o, usize::from(a));
        }
        self.plans.draws.clear();
    }
}
