//! What reaches the coordinator: messages from the world and the agents (each checked
//! against its sender), the news of a node that ended or of the user's Ctrl-C, and the
//! heartbeats that find an agent that hangs (their state: `heartbeats.rs`).

use super::driver::Driver;
use super::nodes::{NodeEvent, Nodes};
use anyhow::{bail, Result};
use shared::messages::agent_to_coordinator::AgentToCoordinator;
use shared::messages::coordinator_to_agent::CoordinatorToAgent;
use shared::messages::world_to_coordinator::WorldToCoordinator;
use shared::messages::{decode, direction_of, encode, DecodeError, Direction};
use shared::transport::{Incoming, Peer, Received, Transport};
use std::time::{Duration, Instant};

/// A message from upstream (the world or an agent), or the news that an agent died.
#[derive(Debug)]
pub(super) enum Up {
    World(WorldToCoordinator),
    Agent(AgentToCoordinator),
    Died(u32, String),
}

impl Up {
    pub(super) fn describe(&self) -> String {
        match self {
            Up::World(m) => format!("world-server: {m:?}"),
            Up::Agent(m) => format!("agent: {m:?}"),
            Up::Died(i, why) => format!("agent {i} died: {why}"),
        }
    }
}

/// How long a run asked to stop (SIGINT, SIGTERM) may go on to finish the episode under
/// way and take its checkpoint: a small swarm does both within milliseconds and stops
/// cleanly, as before; a large one (an episode of seconds at 1,000 agents) stops in the
/// middle of it, its state being the last checkpoint's (`--resume` goes on from there).
/// A second signal stops at once.
pub(super) const STOP_GRACE: Duration = Duration::from_millis(250);

/// The user asked the run to stop and it could not finish the episode under way (or its
/// checkpoint) within [`STOP_GRACE`].
#[derive(Debug, thiserror::Error)]
#[error("interrupted (SIGINT or SIGTERM): the episode under way was not finished")]
pub(super) struct Interrupted;

/// The world-server ended while the run needed it (a run whose world-server may be
/// restarted rolls back to its last checkpoint: `world_restart.rs`).
#[derive(Debug, thiserror::Error)]
#[error("the world-server exited unexpectedly ({status}) while the coordinator waited for {during}; the run can be continued with --resume")]
pub(super) struct WorldDied {
    pub status: String,
    pub during: String,
}

impl<T: Transport, N: Nodes> Driver<T, N> {
    /// The next upstream message within `patience` (`None` if none came), watching the
    /// nodes and the user meanwhile.
    pub(super) fn poll(&mut self, what: &str, patience: Duration) -> Result<Option<Up>> {
        let started = Instant::now();
        loop {
            while let Some(ev) = self.nodes.next_event() {
                match ev {
                    NodeEvent::Interrupted => {
                        self.interrupted = true;
                        if self.interrupted_at.is_some() {
                            tracing::warn!("interrupted again: stopping now");
                            bail!(Interrupted);
                        }
                        tracing::warn!(
                            "interrupted: stopping after this episode if it ends within {STOP_GRACE:?}, else now"
                        );
                        self.interrupted_at = Some(Instant::now());
                    }
                    NodeEvent::Exited {
                        who: Peer::Agent(i),
                        instance,
                        status,
                    } => {
                        // An earlier process of the module (killed for silence, say) is
                        // news already heard.
                        if self.nodes.instance(Peer::Agent(i)) == Some(instance) {
                            return Ok(Some(Up::Died(i, status)));
                        }
                    }
                    NodeEvent::Exited {
                        who: Peer::World,
                        instance,
                        status,
                    } => {
                        // A world-server replaced after it died is news already heard.
                        if self.nodes.instance(Peer::World) == Some(instance) {
                            return Err(WorldDied {
                                status,
                                during: what.to_string(),
                            }
                            .into());
                        }
                    }
                    NodeEvent::Exited { who, status, .. } => {
                        bail!("{who} exited unexpectedly ({status}) while the coordinator waited for {what}; the run can be continued with --resume");
                    }
                }
            }
            if self
                .interrupted_at
                .is_some_and(|t| t.elapsed() >= STOP_GRACE)
            {
                bail!(Interrupted);
            }
            let msg = self.t.recv(Duration::from_millis(20))?;
            if let Some(up) = self.heartbeat(msg.is_none()) {
                return Ok(Some(up));
            }
            if let Some(msg) = msg {
                if let Some(up) = self.take(msg)? {
                    return Ok(Some(up));
                }
            }
            if started.elapsed() > patience {
                return Ok(None);
            }
        }
    }

    /// One message just received: an upstream message to act on, or nothing (a
    /// heartbeat's answer, or something refused).
    fn take(&mut self, Received { from, msg }: Received) -> Result<Option<Up>> {
        let bytes = match msg {
            Incoming::Ctrl(bytes) => bytes,
            Incoming::Hot(f) => {
                tracing::warn!(?f, "hot frame sent to the coordinator; ignored");
                return Ok(None);
            }
        };
        let up = if direction_of(&bytes) == Some(Direction::WorldToCoordinator as u8) {
            decode(Direction::WorldToCoordinator, &bytes).map(Up::World)
        } else {
            decode(Direction::AgentToCoordinator, &bytes).map(Up::Agent)
        };
        // Bound to the sending transport: the world speaks for itself, an agent for its
        // own module only.
        let genuine = match &up {
            Ok(Up::World(_)) => from == Peer::World,
            Ok(Up::Agent(m)) => from == Peer::Agent(m.module()),
            _ => true,
        };
        if !genuine {
            self.refused += 1;
            tracing::warn!(
                sender = %from,
                what = up.as_ref().map(Up::describe).unwrap_or_default(),
                "control message in another process's name refused"
            );
            return Ok(None);
        }
        match up {
            Ok(Up::Agent(AgentToCoordinator::Pong { module, .. })) => {
                if let Some(Some(w)) = self.hb.watch.get_mut(module as usize) {
                    *w = (Instant::now(), 0);
                }
                Ok(None)
            }
            Ok(u) => Ok(Some(u)),
            Err(e @ DecodeError::Version { .. }) => {
                bail!("a process of the run speaks another protocol: {e}")
            }
            Err(e) => {
                self.refused += 1;
                tracing::warn!(error = %e, "undecodable control message refused");
                Ok(None)
            }
        }
    }

    /// Sends the heartbeat pings when due; with the inbox `drained` (every answer so far
    /// read), reports (and kills) an agent that stopped answering them.
    fn heartbeat(&mut self, drained: bool) -> Option<Up> {
        let now = Instant::now();
        let gap = now.duration_since(self.hb.last_look);
        self.hb.last_look = now;
        if gap > self.hb.interval {
            // The coordinator itself was away longer than a heartbeat's interval: every
            // agent's silence starts again from now.
            tracing::debug!(?gap, "heartbeats not looked at for a while; silence reset");
            for (heard, unanswered) in self.hb.watch.iter_mut().flatten() {
                *heard = now;
                *unanswered = 0;
            }
        }
        if now.duration_since(self.hb.last_round) >= self.hb.interval {
            self.hb.last_round = now;
            self.hb.nonce += 1;
            let ping = encode(
                Direction::CoordinatorToAgent,
                &CoordinatorToAgent::Ping {
                    nonce: self.hb.nonce,
                },
            );
            for i in 0..self.roster.n {
                if self.is_dead(i) {
                    continue;
                }
                if let Some((_, unanswered)) = &mut self.hb.watch[i as usize] {
                    match self.t.send_ctrl(Peer::Agent(i), &ping) {
                        Ok(()) => *unanswered += 1,
                        Err(e) => tracing::debug!(module = i, error = %e, "ping not sent"),
                    }
                }
            }
        }
        if !drained {
            return None;
        }
        for i in 0..self.roster.n {
            let Some((heard, unanswered)) = self.hb.watch[i as usize] else {
                continue;
            };
            let silent = now.duration_since(heard);
            if self.is_dead(i) || unanswered < 2 || silent <= self.opts.agent_timeout {
                continue;
            }
            self.hb.watch[i as usize] = None;
            self.kill_silent(&[i], "heartbeats");
            return Some(Up::Died(
                i,
                format!("no answer to {unanswered} heartbeats in {silent:?}"),
            ));
        }
        None
    }

    /// Watches agent `i`'s heartbeats from now on.
    pub(super) fn watch(&mut self, i: u32) {
        self.hb.watch[i as usize] = Some((Instant::now(), 0));
    }

    /// Stops watching agent `i`'s heartbeats.
    pub(super) fn unwatch(&mut self, i: u32) {
        self.hb.watch[i as usize] = None;
    }

    /// What the run's nodes are doing (for the error of a stuck run): the world-server,
    /// and every agent that is not simply asleep waiting.
    fn stuck_report(&self) -> String {
        let mut parts = vec![format!(
            "world-server {}",
            self.nodes.describe(Peer::World).text
        )];
        for i in 0..self.roster.n {
            let d = self.nodes.describe(Peer::Agent(i));
            if !d.waiting {
                parts.push(format!("agent {i} {}", d.text));
            }
        }
        if parts.len() == 1 {
            parts.push(format!("all {} agents asleep", self.roster.n));
        }
        parts.join("; ")
    }

    /// The next upstream message, or an error after `patience`.
    pub(super) fn next_within(&mut self, what: &str, patience: Duration) -> Result<Up> {
        match self.poll(what, patience)? {
            Some(u) => Ok(u),
            None => bail!(
                "no progress for {patience:?} while waiting for {what}; {}",
                self.stuck_report()
            ),
        }
    }

    /// The next upstream message, or an error after the step timeout.
    pub(super) fn next(&mut self, what: &str) -> Result<Up> {
        self.next_within(what, self.opts.step_timeout)
    }
}
