//! The coordinator's side of a swarm run: who is in the run, and sending to the world and
//! the agents. The rest of the driver's work is in the files beside this one (see the
//! module doc of `swarm`).

use super::heartbeats::Heartbeats;
use super::nodes::Nodes;
use super::SwarmOptions;
use anyhow::{Context, Result};
use learning::checkpoint::Checkpoint;
use shared::config::RunConfig;
use shared::messages::coordinator_to_agent::CoordinatorToAgent;
use shared::messages::coordinator_to_world::CoordinatorToWorld;
use shared::messages::{encode, Direction};
use shared::transport::{Peer, Transport, TransportError};

/// Who takes part in the run now.
#[derive(Clone, Debug)]
pub(super) struct Roster {
    /// Agents in use (an IGAPS stage's size; else the robot's).
    pub n: u32,
    /// Agents the run's layout has room for (the target robot's modules).
    pub agents: u32,
    /// The seed of the stage under way (the run's seed outside IGAPS): restarted agents
    /// without a checkpoint draw from its streams.
    pub stage_seed: u64,
    /// Modules whose agent is gone (inert in the world until restarted).
    pub dead: Vec<bool>,
    /// Restarts so far, by module.
    pub restarts: Vec<u32>,
}

/// The coordinator of a swarm run on transport `T`, its nodes run by `N`.
pub struct Driver<T, N> {
    pub(super) t: T,
    pub(super) nodes: N,
    pub(super) cfg: RunConfig,
    pub(super) opts: SwarmOptions,
    pub(super) roster: Roster,
    pub(super) hb: Heartbeats,
    /// What happened in the current episode (the `event` column).
    pub(super) events: Vec<String>,
    /// The user asked us to stop.
    pub(super) interrupted: bool,
    /// When the user first asked (see [`super::inbox::STOP_GRACE`]).
    pub(super) interrupted_at: Option<std::time::Instant>,
    /// Control messages refused (undecodable, or in another process's name).
    pub(super) refused: u64,
    /// Requests the world-server refused so far (its last `EpisodeDone`).
    pub(super) world_refused: u64,
    /// The last checkpoint written or resumed from.
    pub(super) last_checkpoint: Option<Checkpoint>,
    /// Times the world-server was restarted so far (`world_restart.rs`).
    pub(super) world_restarts: u32,
    /// The learning messages of each episode.
    pub(super) traffic: super::traffic::Traffic,
    /// The reward baseline (`reward.baseline`): the agents learn from the robot's reward
    /// minus its running mean, as the engine's learners do.
    pub(super) baseline: learning::reward::Baseline,
}

impl<T: Transport, N: Nodes> Driver<T, N> {
    /// The driver of run `cfg` for a robot of `agents` modules, on the coordinator's
    /// endpoint `t`, its nodes run by `nodes`.
    pub fn new(t: T, nodes: N, cfg: &RunConfig, agents: u32, opts: &SwarmOptions) -> Self {
        let n = agents as usize;
        Driver {
            t,
            nodes,
            cfg: cfg.clone(),
            roster: Roster {
                n: agents,
                agents,
                stage_seed: cfg.seed,
                dead: vec![false; n],
                restarts: vec![0; n],
            },
            hb: Heartbeats::new(opts.agent_timeout, n),
            opts: opts.clone(),
            events: Vec::new(),
            interrupted: false,
            interrupted_at: None,
            refused: 0,
            world_refused: 0,
            last_checkpoint: None,
            world_restarts: 0,
            traffic: Default::default(),
            baseline: learning::reward::Baseline::new(cfg.reward.baseline, 1),
        }
    }

    /// The modules whose agent is alive.
    pub(super) fn living(&self) -> impl Iterator<Item = u32> + '_ {
        (0..self.roster.n).filter(|&i| !self.roster.dead[i as usize])
    }

    pub(super) fn is_dead(&self, i: u32) -> bool {
        self.roster.dead[i as usize]
    }

    /// Sends `msg` to every living agent; a failed send does not stop the others. An
    /// agent whose endpoint is gone is failed (its death may not have reached the
    /// coordinator's watch yet: the transport can know first); any other failure is
    /// returned once all were tried.
    pub(super) fn tell_agents(&mut self, msg: &CoordinatorToAgent) -> Result<()> {
        self.tell_agents_but(msg, &[])
    }

    /// As [`Driver::tell_agents`], to the living agents not in `except` (sorted).
    pub(super) fn tell_agents_but(
        &mut self,
        msg: &CoordinatorToAgent,
        except: &[u32],
    ) -> Result<()> {
        let bytes = encode(Direction::CoordinatorToAgent, msg);
        let mut first_failure = None;
        for (i, e) in self.send_to_living(&bytes, except) {
            if e.is_absent_peer() {
                self.gone(i, &format!("its endpoint was gone ({e})"))?;
            } else {
                tracing::warn!(module = i, error = %e, "not delivered to agent {i}");
                first_failure.get_or_insert((i, e));
            }
        }
        match first_failure {
            None => Ok(()),
            Some((i, e)) => Err(e).with_context(|| format!("sending to agent {i}")),
        }
    }

    /// Tells every living agent to stop; one that cannot hear it is logged (at a run's
    /// end, or before a world-server restart, an agent already gone is no failure).
    pub(super) fn shutdown_agents(&mut self) {
        let bytes = encode(Direction::CoordinatorToAgent, &CoordinatorToAgent::Shutdown);
        for (i, e) in self.send_to_living(&bytes, &[]) {
            tracing::debug!(module = i, error = %e, "shutdown not delivered to agent {i}");
        }
    }

    /// Sends every living agent not in `except` (sorted) the bytes `bytes`; the sends
    /// that failed.
    fn send_to_living(&mut self, bytes: &[u8], except: &[u32]) -> Vec<(u32, TransportError)> {
        let living: Vec<u32> = self
            .living()
            .filter(|i| except.binary_search(i).is_err())
            .collect();
        living
            .into_iter()
            .filter_map(|i| {
                self.t
                    .send_ctrl(Peer::Agent(i), bytes)
                    .err()
                    .map(|e| (i, e))
            })
            .collect()
    }

    pub(super) fn tell_agent(&mut self, i: u32, msg: &CoordinatorToAgent) -> Result<()> {
        self.t
            .send_ctrl(Peer::Agent(i), &encode(Direction::CoordinatorToAgent, msg))
            .with_context(|| format!("sending to agent {i}"))
    }

    pub(super) fn tell_world(&mut self, msg: &CoordinatorToWorld) -> Result<()> {
        self.t
            .send_ctrl(Peer::World, &encode(Direction::CoordinatorToWorld, msg))
            .context("sending to the world-server")
    }

    /// Tells everyone to stop, whatever happened: every node hears it that can (a failed
    /// send to one is logged and does not keep the others from hearing it).
    /// Kills every node at once (a run asked to stop: see `run::drive`).
    pub(super) fn kill_all(&mut self) {
        for i in 0..self.roster.agents {
            self.nodes.kill(Peer::Agent(i));
        }
        self.nodes.kill(Peer::World);
    }

    pub(super) fn shutdown_all(&mut self) {
        if let Err(e) = self.tell_world(&CoordinatorToWorld::Shutdown) {
            tracing::debug!(error = %format!("{e:#}"), "shutdown not delivered to the world-server");
        }
        self.shutdown_agents();
    }
}

/// Milliseconds since the Unix epoch (for failure reports a test can time).
pub(super) fn unix_ms() -> u128 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_millis())
        .unwrap_or(0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::swarm::nodes::NodeState;
    use shared::messages::decode;
    use shared::transport::{Incoming, MemoryHub, SwarmLayout};
    use std::time::Duration;

    /// Nodes nobody runs (the test opens the endpoints itself).
    struct NoNodes;

    impl Nodes for NoNodes {
        fn start(&mut self, _: Peer, _: &str) -> Result<u64> {
            anyhow::bail!("not here")
        }
        fn next_event(&mut self) -> Option<super::super::nodes::NodeEvent> {
            None
        }
        fn instance(&self, _: Peer) -> Option<u64> {
            None
        }
        fn pid(&self, _: Peer) -> Option<u32> {
            None
        }
        fn kill(&mut self, _: Peer) {}
        fn describe(&self, _: Peer) -> NodeState {
            NodeState {
                text: String::new(),
                waiting: true,
            }
        }
        fn finish(self, _: Duration) {}
    }

    /// The next control message of endpoint `a` (within a second), decoded.
    fn next_ctrl<M: serde::de::DeserializeOwned>(a: &mut impl Transport, dir: Direction) -> M {
        match a.recv(Duration::from_secs(1)).expect("recv").map(|r| r.msg) {
            Some(Incoming::Ctrl(b)) => decode::<M>(dir, &b).expect("decodes"),
            other => panic!("{}: {other:?}", a.me()),
        }
    }

    /// A send that fails (agent 0 has no endpoint) does not keep the others from hearing
    /// the shutdown (`let _ = tell_agents(Shutdown)` used to stop at the first failure).
    #[test]
    fn a_failed_send_does_not_keep_the_other_agents_from_hearing() {
        let layout = SwarmLayout::new("driver-to-agents", 3, 4096);
        let hub = MemoryHub::new(&layout).expect("hub");
        let coordinator = hub.endpoint(Peer::Coordinator).expect("endpoint");
        let mut a1 = hub.endpoint(Peer::Agent(1)).expect("endpoint");
        let mut a2 = hub.endpoint(Peer::Agent(2)).expect("endpoint");
        let cfg = RunConfig::default();
        let mut d = Driver::new(coordinator, NoNodes, &cfg, 3, &SwarmOptions::default());
        d.shutdown_agents();
        for a in [&mut a1, &mut a2] {
            let m: CoordinatorToAgent = next_ctrl(a, Direction::CoordinatorToAgent);
            assert_eq!(m, CoordinatorToAgent::Shutdown);
        }
    }

    /// An agent whose endpoint is gone when the coordinator sends to it is a failed
    /// agent (its module made inert in the world), not the end of the run: the
    /// transport can know of a death before the coordinator's watch does (a remote
    /// agent's link dropped). The others still hear the message.
    #[test]
    fn an_agent_found_gone_by_a_send_is_failed_not_fatal() {
        let layout = SwarmLayout::new("driver-gone", 3, 4096);
        let hub = MemoryHub::new(&layout).expect("hub");
        let coordinator = hub.endpoint(Peer::Coordinator).expect("endpoint");
        let mut world = hub.endpoint(Peer::World).expect("endpoint");
        let mut a1 = hub.endpoint(Peer::Agent(1)).expect("endpoint");
        let mut a2 = hub.endpoint(Peer::Agent(2)).expect("endpoint");
        let cfg = RunConfig::default();
        let mut d = Driver::new(coordinator, NoNodes, &cfg, 3, &SwarmOptions::default());
        d.tell_agents(&CoordinatorToAgent::EpisodeEnd {
            episode: 0,
            reward: 1.0,
        })
        .expect("agent 0's absence is a failure of agent 0 only");
        assert!(d.is_dead(0));
        assert!(!d.is_dead(1) && !d.is_dead(2));
        assert_eq!(d.events, vec!["agent-0-died".to_string()]);
        let m: CoordinatorToWorld = next_ctrl(&mut world, Direction::CoordinatorToWorld);
        assert_eq!(
            m,
            CoordinatorToWorld::SetInert {
                module: 0,
                inert: true
            }
        );
        for a in [&mut a1, &mut a2] {
            let m: CoordinatorToAgent = next_ctrl(a, Direction::CoordinatorToAgent);
            assert!(matches!(
                m,
                CoordinatorToAgent::EpisodeEnd { episode: 0, .. }
            ));
        }
    }
}
