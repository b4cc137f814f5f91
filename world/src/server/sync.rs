//! The synchronous episode on the world-server's side: each turn of the episode core's
//! order is a `YourTurn` frame to the module's agent and the wait for its `Act`.

use super::{World, WorldError};
use crate::episode::Turn;
use shared::messages::agent_to_world::AgentToWorld;
use shared::messages::world_to_agent::WorldToAgent;
use shared::transport::{Incoming, Peer, StateBroadcast, Transport};
use std::time::{Duration, Instant};

/// How a module's turn ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum TurnEnd {
    /// Its agent acted.
    Acted(u8),
    /// Planned rounds: its agent's plan or table came (`plans.rs` holds it).
    Planned,
    /// It became inert while the world waited (the coordinator said so, or it stayed
    /// silent past the turn timeout and the coordinator is there to hear it).
    Inert,
    /// Nothing decisive yet.
    Waiting,
}

impl<T: Transport + StateBroadcast> World<T> {
    /// One synchronous episode: T rounds, each in a fresh random order, each module
    /// observing just before its own turn (the episode core the engine plays too); the
    /// lattice is published after every round.
    pub(super) fn run_sync(&mut self, episode: u32, beta: f64) -> Result<(), WorldError> {
        self.core.begin();
        loop {
            match self.core.next_turn() {
                Turn::Act { module: id, step } => {
                    let turn = WorldToAgent::YourTurn {
                        module: id,
                        episode,
                        step,
                        observation: self.core.observe(id),
                        beta,
                    };
                    if !self.send_to_agent(id, episode, &turn)? {
                        continue;
                    }
                    self.round_stats.frames += 1;
                    if let TurnEnd::Acted(action) = self.await_act(id, episode, step)? {
                        self.core.apply(id, usize::from(action));
                        self.round_stats.turns += 1;
                    }
                }
                Turn::RoundEnd { step } => {
                    self.round_stats.rounds += 1;
                    self.publish(episode, step)
                }
                Turn::EpisodeEnd => return Ok(()),
            }
        }
    }

    /// Waits for module `id`'s action for (episode, step); refuses and counts any other
    /// request (another id speaking out of turn, a stale step, a bad action).
    fn await_act(&mut self, id: u32, episode: u32, step: u32) -> Result<TurnEnd, WorldError> {
        self.await_turn(id, episode, step, |w, msg| {
            w.take_act(msg, id, episode, step)
        })
    }

    /// Waits while module `id`'s turn in (episode, step) is undecided: every message goes
    /// to `take` until it says how the turn ended; past the turn timeout the module is
    /// reported silent. Every round protocol waits here.
    pub(super) fn await_turn(
        &mut self,
        id: u32,
        episode: u32,
        step: u32,
        mut take: impl FnMut(&mut Self, Incoming) -> Result<TurnEnd, WorldError>,
    ) -> Result<TurnEnd, WorldError> {
        let started = Instant::now();
        loop {
            // The turn timeout is checked after every message too, not only when the
            // inbox is quiet: a flood from other agents must not hide a silent one.
            if let Some(msg) = self.t.recv(Duration::from_millis(200))? {
                let end = take(self, msg)?;
                if end != TurnEnd::Waiting {
                    return Ok(end);
                }
            }
            if started.elapsed() > self.opts.turn_timeout {
                return self.turn_timed_out(id, episode, step);
            }
        }
    }

    /// Module `id` let its turn in (episode, step) pass the timeout: the coordinator
    /// decides (kill and restart, inert, or abort) and meanwhile the module is a passive
    /// block; without a coordinator the world stops.
    pub(super) fn turn_timed_out(
        &mut self,
        id: u32,
        episode: u32,
        step: u32,
    ) -> Result<TurnEnd, WorldError> {
        if !self.coordinator_alive()? {
            return Err(WorldError::AgentSilent {
                module: id,
                episode,
                step,
                timeout: self.opts.turn_timeout,
                alive: self.t.peer_alive(Peer::Agent(id))?,
            });
        }
        // The coordinator decides; whether the process lives it knows better (its child's
        // exit), so no scan of the transport's nodes here.
        tracing::warn!(id, step, "synchronous turn");
        self.report_silent(id, episode)?;
        Ok(TurnEnd::Inert)
    }

    /// One message while module `id`'s action for (episode, step) is awaited: the action,
    /// the news that the module is inert now, or anything else refused, counted or
    /// obeyed.
    fn take_act(
        &mut self,
        msg: Incoming,
        id: u32,
        episode: u32,
        step: u32,
    ) -> Result<TurnEnd, WorldError> {
        match msg {
            Incoming::Hot(f) if !self.sent_by_its_module(&f) => {}
            Incoming::Hot(f) => match AgentToWorld::decode(&f, self.cfg.actions.count()) {
                Ok(AgentToWorld::Act {
                    module,
                    episode: e,
                    step: s,
                    action,
                }) if module == id && e == episode && s == step => {
                    return Ok(TurnEnd::Acted(action));
                }
                other => {
                    refuse!(
                        self,
                        ?other,
                        expected = id,
                        "request refused: not this module's turn"
                    );
                }
            },
            Incoming::Ctrl(_) if !self.sent_by_the_coordinator() => {}
            Incoming::Ctrl(bytes) => {
                if self.control_mid_episode(&bytes)? == Some(id) {
                    return Ok(TurnEnd::Inert);
                }
            }
        }
        Ok(TurnEnd::Waiting)
    }
}
