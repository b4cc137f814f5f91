//! The heartbeats' state (the coordinator's pings to the agents; `inbox.rs` sends and
//! counts them).

use std::time::{Duration, Instant};

/// Heartbeats: the coordinator pings every watched agent each `interval`; an agent that
/// left two pings unanswered for longer than the agent timeout is taken for hung.
#[derive(Clone, Debug)]
pub(super) struct Heartbeats {
    pub(super) interval: Duration,
    pub(super) last_round: Instant,
    /// When the coordinator last looked at the heartbeats: silence is counted only while
    /// it keeps looking (a coordinator that was stopped, or waited for the core behind the
    /// swarm, did not hear the answers that came meanwhile: it is not the agents' fault).
    pub(super) last_look: Instant,
    pub(super) nonce: u64,
    /// Per module: when it was last heard and how many pings it left unanswered since;
    /// `None` while it is not watched (not registered yet, or gone).
    pub(super) watch: Vec<Option<(Instant, u32)>>,
}

impl Heartbeats {
    /// Heartbeats for `agents` agents that count as hung after `agent_timeout`.
    pub(super) fn new(agent_timeout: Duration, agents: usize) -> Heartbeats {
        Heartbeats {
            interval: (agent_timeout / 2).clamp(Duration::from_millis(100), Duration::from_secs(5)),
            last_round: Instant::now(),
            last_look: Instant::now(),
            nonce: 0,
            watch: vec![None; agents],
        }
    }
}
