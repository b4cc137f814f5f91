//! The agent's side of a batched synchronous round (`world::server::RoundProtocol::
//! Batched`): at the round's start the world tells every module what it sees; the agent
//! draws its uniform for the round and proposes the action; if the module's view changed
//! before its turn, the world asks again and the agent chooses with the same draw. The
//! step is counted once the round's choice is final (the next round's start, or before the
//! episode's counters are read), so the counters, the stream and the choices are the
//! turn-by-turn protocol's, draw for draw.

use super::{Agent, AgentError};
use shared::messages::agent_to_world::AgentToWorld;
use shared::transport::{Peer, Transport};

/// The choice of the round under way, not counted yet.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct Proposal {
    episode: u32,
    step: u32,
    observation: u32,
    action: usize,
    /// The round's uniform draw.
    u: f64,
}

impl<T: Transport> Agent<T> {
    /// Round `step` of `episode` begins and the module sees `observation`: the previous
    /// round's choice is counted, a fresh uniform drawn, the proposal sent.
    pub(super) fn on_round_start(
        &mut self,
        episode: u32,
        step: u32,
        observation: u32,
        beta: f64,
    ) -> Result<(), AgentError> {
        if self.episode != Some(episode) {
            // A proposal of an episode that never ended here (the run went back to a
            // checkpoint) is not this episode's.
            self.proposal = None;
            self.learner.begin_episode(beta);
            self.episode = Some(episode);
        }
        self.settle_round();
        let u = shared::rng::unit(&mut self.rng);
        let action = self.learner.choose(observation, u);
        self.proposal = Some(Proposal {
            episode,
            step,
            observation,
            action,
            u,
        });
        let reply = AgentToWorld::Act {
            module: self.me,
            episode,
            step,
            action: action as u8,
        };
        Ok(self.t.send_hot(Peer::World, &reply.encode())?)
    }

    /// The module's view changed before its turn in (`episode`, `step`): the choice again,
    /// with the round's draw.
    pub(super) fn on_recheck(
        &mut self,
        episode: u32,
        step: u32,
        observation: u32,
    ) -> Result<(), AgentError> {
        let Some(p) = self
            .proposal
            .as_mut()
            .filter(|p| (p.episode, p.step) == (episode, step))
        else {
            tracing::warn!(
                module = self.me,
                episode,
                step,
                "a recheck for a round without my proposal; ignored"
            );
            return Ok(());
        };
        p.observation = observation;
        p.action = self.learner.choose(observation, p.u);
        let reply = AgentToWorld::Rechosen {
            module: self.me,
            episode,
            step,
            action: p.action as u8,
        };
        Ok(self.t.send_hot(Peer::World, &reply.encode())?)
    }

    /// Counts the round's final choice, if one is pending (and a planned episode's
    /// choices): before a new round and before the episode's counters are read.
    pub(super) fn settle_round(&mut self) {
        if let Some(p) = self.proposal.take() {
            self.learner.record(p.observation, p.action);
        }
        self.settle_plans();
    }
}
