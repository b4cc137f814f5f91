//! Learning by agreement on the agent's side (docs/MODEL.md, "Learning by agreement"):
//! at an episode's end the world tells this module its own displacement and its living
//! face neighbours (`Contact`), and the module runs its agreement session with those
//! neighbours directly, agent to agent ([`AgentToAgent::Agree`] over the mesh routes).
//! Neither the coordinator nor the world carries a reward or a counter; when the rounds
//! are done the module updates its own policy and tells the coordinator `Agreed` (its
//! checksum and the messages it sent). A neighbour that dies is dropped and the others
//! agree on.

use super::{Agent, AgentError};
use crate::agreement::{Agree, Session};
use shared::messages::agent_to_agent::AgentToAgent;
use shared::messages::agent_to_coordinator::AgentToCoordinator;
use shared::messages::world_to_agent::Neighbours;
use shared::messages::{decode, encode, Direction};
use shared::transport::{Peer, Transport};
use std::time::{Duration, Instant};

/// How long a session waits without progress before it asks whether the neighbours it
/// waits for are still alive.
const STALL: Duration = Duration::from_millis(300);

/// The agent's agreement state between two episodes.
#[derive(Debug, Default)]
pub(super) struct AgreementState {
    /// The session under way.
    session: Option<Session>,
    /// Neighbours' messages that came before this module's own `Contact`.
    early: Vec<Agree>,
    /// Bytes of agreement messages sent in the session under way.
    bytes: u64,
    /// The session's last progress (a round done, a message in).
    progress: Option<Instant>,
}

impl<T: Transport> Agent<T> {
    /// The world's `Contact` at the end of `episode`: start the agreement.
    pub(super) fn on_contact(
        &mut self,
        episode: u32,
        displacement: i64,
        neighbours: Neighbours,
    ) -> Result<(), AgentError> {
        self.settle_rounds();
        let own = self.learner.episode_counts();
        let spec = self.cfg.agreement_spec();
        let mut s = Session::new(
            spec,
            self.me,
            episode,
            displacement,
            neighbours.as_slice(),
            &own,
        );
        let early = std::mem::take(&mut self.agreement.early);
        for m in early {
            if m.episode == episode {
                s.deliver(m);
            } else if m.episode > episode {
                self.agreement.early.push(m);
            }
        }
        self.agreement.session = Some(s);
        self.agreement.bytes = 0;
        self.agreement.progress = Some(Instant::now());
        self.pump_agreement()
    }

    /// A control message from another agent, `sender` (only agreement messages are taken
    /// from agents; their sender must be the module they speak for).
    pub(super) fn on_agent_message(
        &mut self,
        sender: Peer,
        bytes: &[u8],
    ) -> Result<(), AgentError> {
        let AgentToAgent::Agree(m) = match decode::<AgentToAgent>(Direction::AgentToAgent, bytes) {
            Ok(m) => m,
            Err(e) => {
                tracing::warn!(module = self.me, ?sender, error = %e, "bad agreement message; ignored");
                return Ok(());
            }
        };
        if sender != Peer::Agent(m.from) {
            tracing::warn!(
                module = self.me,
                ?sender,
                from = m.from,
                "agreement message in another's name; ignored"
            );
            return Ok(());
        }
        match &mut self.agreement.session {
            Some(s) if s.episode() == m.episode => {
                if s.deliver(m) {
                    self.agreement.progress = Some(Instant::now());
                }
            }
            _ => self.agreement.early.push(m),
        }
        self.pump_agreement()
    }

    /// Sends this round's message, does every round whose messages are in, and at the end
    /// updates the learner and tells the coordinator.
    fn pump_agreement(&mut self) -> Result<(), AgentError> {
        loop {
            let Some(s) = self.agreement.session.as_mut() else {
                return Ok(());
            };
            if let Some(m) = s.outgoing() {
                let bytes = encode(Direction::AgentToAgent, &AgentToAgent::Agree(m.clone()));
                let to: Vec<u32> = s.neighbours().to_vec();
                for j in to {
                    match self.t.send_ctrl(Peer::Agent(j), &bytes) {
                        Ok(()) => self.agreement.bytes += bytes.len() as u64,
                        Err(e) if e.is_absent_peer() => {
                            tracing::warn!(
                                module = self.me,
                                neighbour = j,
                                "neighbour gone; agreement goes on without it"
                            );
                            if let Some(s) = self.agreement.session.as_mut() {
                                s.drop_neighbour(j);
                            }
                        }
                        Err(e) => return Err(e.into()),
                    }
                }
                continue;
            }
            if s.step() {
                self.agreement.progress = Some(Instant::now());
                continue;
            }
            if !s.is_done() {
                return Ok(());
            }
            let Some(s) = self.agreement.session.take() else {
                return Ok(());
            };
            let own = self.learner.episode_counts();
            s.update(&mut self.learner, &own);
            let msg = AgentToCoordinator::Agreed {
                module: self.me,
                episode: s.episode(),
                checksum: self.learner.checksum(),
                moved: self.moved,
                messages: s.sent,
                bytes: self.agreement.bytes,
            };
            tracing::debug!(
                module = self.me,
                episode = s.episode(),
                messages = s.sent,
                bytes = self.agreement.bytes,
                "agreement done"
            );
            self.tell_coordinator(&msg)?;
            return Ok(());
        }
    }

    /// Between messages: a session that has waited long drops the neighbours whose agent
    /// is gone and goes on.
    pub(super) fn agreement_idle(&mut self) -> Result<(), AgentError> {
        let Some(s) = self.agreement.session.as_ref() else {
            return Ok(());
        };
        if self.agreement.progress.is_some_and(|t| t.elapsed() < STALL) {
            return Ok(());
        }
        let mut dead = Vec::new();
        for j in s.awaiting() {
            if !self.t.peer_alive(Peer::Agent(j))? {
                dead.push(j);
            }
        }
        self.agreement.progress = Some(Instant::now());
        if dead.is_empty() {
            return Ok(());
        }
        if let Some(s) = self.agreement.session.as_mut() {
            for j in dead {
                tracing::warn!(
                    module = self.me,
                    neighbour = j,
                    "neighbour died; agreement goes on without it"
                );
                s.drop_neighbour(j);
            }
        }
        self.pump_agreement()
    }

    /// Whether an agreement session waits for messages.
    pub(super) fn agreeing(&self) -> bool {
        self.agreement.session.is_some()
    }

    /// Keeps an agreement message that came mid-episode (a neighbour that finished its
    /// asynchronous episode first) for the session to come (`sender`: who sent it).
    pub(super) fn keep_agent_message(&mut self, sender: Peer, bytes: &[u8]) {
        match decode::<AgentToAgent>(Direction::AgentToAgent, bytes) {
            Ok(AgentToAgent::Agree(m)) if sender == Peer::Agent(m.from) => {
                self.agreement.early.push(m)
            }
            _ => tracing::warn!(
                module = self.me,
                ?sender,
                "bad agreement message mid-episode; ignored"
            ),
        }
    }
}
