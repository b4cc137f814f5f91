//! Message transport between the processes of a swarm.
//!
//! Every participant ([`Peer`]) owns one *inbox* and holds *outboxes* to the
//! peers it talks to. Two kinds of messages exist:
//!
//! * [`HotFrame`]: a small fixed-size frame for the per-step hot path
//!   (observe / act), sent without serialization;
//! * control messages: opaque byte strings (the caller serializes) of at most
//!   [`SwarmLayout::max_ctrl_bytes`] bytes.
//!
//! Routing rules (enforced by every backend, see [`Routes`] and
//! [`SwarmLayout::check_route`]): agents send to the world and the coordinator;
//! the world sends to the coordinator and every agent; the coordinator sends to
//! the world and every agent. With [`Routes::Mesh`] agents may also send to each
//! other (for protocols between neighbours); by default ([`Routes::Star`]) they
//! never talk to each other directly.
//!
//! Besides the point-to-point traffic the world can broadcast the lattice state
//! ([`StateBroadcast`]) to any number (possibly zero) of observers
//! ([`StateObserver`]); broadcasting never blocks and never fails because
//! nobody is watching. Observers may miss states (they are lossy by design),
//! point-to-point traffic is never dropped silently.
//!
//! Backends (each passes the same contract suite, `contract`):
//! * iceoryx2 shared memory between processes of one host: the crate `transport-ipc`;
//! * [`memory`]: in-process channels, for the protocol tests on threads;
//! * Zenoh over TCP between hosts: the crate `transport-zenoh` (its own crate, so that
//!   builds without it never compile Zenoh).
//!
//! Errors ([`TransportError`]) name what failed in the protocol's terms (a peer,
//! a route, a full inbox); a backend's own typed error is kept as the source.

#[cfg(feature = "clap")]
pub mod args;
#[cfg(any(test, feature = "contract"))]
pub mod contract;
pub mod memory;
pub mod stamp;

use std::fmt;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

#[cfg(feature = "clap")]
pub use args::{TransportArgs, NO_ZENOH};
pub use memory::{MemoryHub, MemoryStateWatcher, MemoryTransport};

// The buffers every backend gives an inbox and a state watcher (the iceoryx2 backend's
// services are sized by them; the memory and Zenoh backends count against them).

/// Buffer of a state watcher's subscriber (older states are overwritten).
pub const STATE_BUFFER_SIZE: usize = 4;

/// Most hot frames one sender may have queued at a receiver (see [`hot_buffer_size`]).
pub const HOT_BUFFER_MAX: usize = 32;
/// Most control messages one sender may have queued at a receiver.
pub const CTRL_BUFFER_MAX: usize = 64;

/// Hot-frame buffer of an inbox with `senders` senders, *per sender*: every backend gives
/// each sender its own queue of this size (iceoryx2: one per publisher-subscriber
/// connection). `senders + 16`, at most [`HOT_BUFFER_MAX`]: no protocol has one sender
/// more than a few frames ahead of its receiver, and a queue that grew with N made the
/// world's and the coordinator's inboxes hold N queues of N slots each (and each sender's data segment N samples): every
/// agent's connection cost the receiver O(N) to set up, the start-up of N agents O(N²)
/// (issue 23, docs/results/scale-diagnosis.txt).
pub fn hot_buffer_size(senders: usize) -> usize {
    (senders + 16).min(HOT_BUFFER_MAX)
}

/// Control buffer of an inbox with `senders` senders, per sender: `2 senders + 16`, at most
/// [`CTRL_BUFFER_MAX`] (see [`hot_buffer_size`]).
pub fn ctrl_buffer_size(senders: usize) -> usize {
    (2 * senders + 16).min(CTRL_BUFFER_MAX)
}

/// A fixed-size frame for the hot path (observe/act), sent zero-copy.
///
/// The meaning of the fields is defined by the protocol layer; the transport
/// only moves the 40 bytes.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub struct HotFrame {
    pub kind: u32,
    pub module: u32,
    pub episode: u32,
    pub step: u32,
    pub a: u64,
    pub b: u64,
}

/// A participant of a swarm.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Peer {
    World,
    Coordinator,
    Agent(u32),
}

impl Peer {
    /// Stable lowercase name: `world`, `coordinator`, `agent-3`. Used for
    /// iceoryx2 node names and service names.
    pub fn name(&self) -> String {
        self.to_string()
    }

    /// Whether `self` may send to `to` under the star routes (see [`Routes`]).
    pub fn may_send_to(&self, to: Peer) -> bool {
        Routes::Star.allows(*self, to)
    }
}

/// Who may send to whom in a swarm. Every process of a run must use the same routes
/// (they size the backends' services).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum Routes {
    /// The world and the coordinator talk to everyone, agents to the world and the
    /// coordinator only.
    #[default]
    Star,
    /// As `Star`, and every agent to every other agent (a protocol between neighbours:
    /// who neighbours whom changes during a run, so the transport allows every pair and
    /// the application decides whom it talks to).
    Mesh,
}

impl Routes {
    /// Whether `from` may send to `to`. Nobody sends to itself.
    pub fn allows(self, from: Peer, to: Peer) -> bool {
        match (from, to) {
            (Peer::Agent(a), Peer::Agent(b)) => self == Routes::Mesh && a != b,
            (Peer::Agent(_), Peer::World | Peer::Coordinator) => true,
            (Peer::World, Peer::World) | (Peer::Coordinator, Peer::Coordinator) => false,
            (Peer::World | Peer::Coordinator, _) => true,
        }
    }
}

impl fmt::Display for Peer {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Peer::World => f.write_str("world"),
            Peer::Coordinator => f.write_str("coordinator"),
            Peer::Agent(i) => write!(f, "agent-{i}"),
        }
    }
}

/// A message taken out of an inbox.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Incoming {
    Hot(HotFrame),
    Ctrl(Vec<u8>),
}

/// What [`Transport::recv`] and [`Transport::try_recv`] return: a message and its sender.
///
/// The sender is the peer the *sending transport* was opened as (the ipc and Zenoh
/// backends write it into every message's header, the memory backend keeps it beside the
/// message), not something the application puts in its payload: a process using this
/// crate cannot send in another peer's name, so a receiver refuses a message in another's
/// name by comparing the name its payload claims with `from`. It is not bound to the OS
/// process: a hostile process writing the run's shared memory directly could still forge
/// it. Application messages only (a backend's own traffic never reaches the caller).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Received {
    /// Who sent the message.
    pub from: Peer,
    pub msg: Incoming,
}

/// How a swarm is laid out: enough for every process to open the same services.
///
/// Every process of a run must use an identical layout (all service limits are
/// derived from it).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SwarmLayout {
    /// Unique per run; all resources of the run live under it, so two swarms
    /// or two parallel tests never see each other. Any string; it is
    /// sanitized (and hashed if needed) into a file-name prefix.
    pub run_id: String,
    /// Number of agent processes (ids `0..agents`).
    pub agents: u32,
    /// Largest control message (bytes) a sender may send in one message. Also
    /// the bound for one broadcast state snapshot.
    pub max_ctrl_bytes: usize,
    /// Who may send to whom.
    pub routes: Routes,
}

impl SwarmLayout {
    /// A layout with the star routes.
    pub fn new(run_id: impl Into<String>, agents: u32, max_ctrl_bytes: usize) -> Self {
        Self {
            run_id: run_id.into(),
            agents,
            max_ctrl_bytes,
            routes: Routes::Star,
        }
    }

    /// This layout with other routes.
    pub fn with_routes(mut self, routes: Routes) -> Self {
        self.routes = routes;
        self
    }

    /// Whether `from` may send to `to` in this swarm (both part of it, routes allow it).
    pub fn may_send(&self, from: Peer, to: Peer) -> bool {
        self.contains(from) && self.contains(to) && self.routes.allows(from, to)
    }

    /// Checks the layout is usable.
    pub fn validate(&self) -> Result<(), TransportError> {
        if self.run_id.is_empty() {
            return Err(TransportError::InvalidLayout("run_id is empty".into()));
        }
        if self.max_ctrl_bytes == 0 {
            return Err(TransportError::InvalidLayout("max_ctrl_bytes is 0".into()));
        }
        if self.agents > MAX_AGENTS {
            return Err(TransportError::InvalidLayout(format!(
                "{} agents requested, at most {MAX_AGENTS} supported",
                self.agents
            )));
        }
        Ok(())
    }

    /// Whether `peer` is part of this swarm.
    pub fn contains(&self, peer: Peer) -> bool {
        match peer {
            Peer::World | Peer::Coordinator => true,
            Peer::Agent(i) => i < self.agents,
        }
    }

    /// Every participant: world, coordinator, agents in id order.
    pub fn peers(&self) -> impl Iterator<Item = Peer> + '_ {
        [Peer::World, Peer::Coordinator]
            .into_iter()
            .chain((0..self.agents).map(Peer::Agent))
    }

    /// The peers `me` sends to, in a stable order.
    pub fn destinations(&self, me: Peer) -> Vec<Peer> {
        self.peers()
            .filter(|p| self.routes.allows(me, *p))
            .collect()
    }

    /// The peers that send to `peer`'s inbox.
    pub fn senders_to(&self, peer: Peer) -> Vec<Peer> {
        self.peers()
            .filter(|p| self.routes.allows(*p, peer))
            .collect()
    }

    /// Checks that `from` may send to `to` within this swarm.
    pub fn check_route(&self, from: Peer, to: Peer) -> Result<(), TransportError> {
        if !self.contains(to) {
            return Err(TransportError::UnknownPeer { peer: to });
        }
        if !self.routes.allows(from, to) {
            return Err(TransportError::NotRoutable { from, to });
        }
        Ok(())
    }
}

/// Upper bound on `SwarmLayout::agents` (keeps service limits sane).
pub const MAX_AGENTS: u32 = 4096;

/// A run id unique within this host: `<owner stamp>-<tag>-<counter>`, the stamp
/// ([`stamp::ProcessStamp`]) naming this process (pid and start time), so that a sweep
/// can tell from the run's files whether their owner is gone. Handy for tests and
/// ad-hoc runs; the coordinator's default.
pub fn unique_run_id(tag: &str) -> String {
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    format!(
        "{}-{tag}-{}",
        stamp::ProcessStamp::me().encode(),
        COUNTER.fetch_add(1, Ordering::Relaxed)
    )
}

/// A backend's own error (iceoryx2's typed errors, a network library's), kept whole as
/// the source of a [`TransportError`].
pub type BackendError = Box<dyn std::error::Error + Send + Sync + 'static>;

/// What went wrong in the transport, in the protocol's terms; whatever the backend said
/// is the error's source.
#[derive(Debug, thiserror::Error)]
pub enum TransportError {
    #[error("invalid swarm layout: {0}")]
    InvalidLayout(String),
    #[error("unknown peer {peer} (not part of this swarm)")]
    UnknownPeer { peer: Peer },
    #[error("{from} does not send to {to} (routing rules)")]
    NotRoutable { from: Peer, to: Peer },
    #[error("operation `{op}` is not available to {peer}")]
    WrongRole { peer: Peer, op: &'static str },
    /// Setting up the endpoint failed; `what` names the resource (an iceoryx2 node,
    /// service or port; a network session).
    #[error("opening {what} failed")]
    Open {
        what: String,
        #[source]
        source: BackendError,
    },
    #[error("control message of {len} bytes exceeds the limit of {max} bytes")]
    MessageTooLarge { len: usize, max: usize },
    /// The backend refused a send; `what` says which part of it.
    #[error("sending to {to} failed ({what})")]
    Send {
        to: Peer,
        what: &'static str,
        #[source]
        source: BackendError,
    },
    #[error("inbox of {to} stayed full for {waited:?}; message not delivered")]
    ReceiverFull { to: Peer, waited: Duration },
    #[error("{to} has no inbox connected (not started yet?); message not delivered")]
    NotConnected { to: Peer },
    #[error("{peer} went away (its inbox disappeared); message not delivered")]
    PeerGone { peer: Peer },
    #[error("receiving on {what} failed")]
    Receive {
        what: String,
        #[source]
        source: BackendError,
    },
    #[error("waiting for messages failed")]
    Wait {
        #[source]
        source: BackendError,
    },
    #[error("finding out which peers are alive failed")]
    Liveness {
        #[source]
        source: BackendError,
    },
    #[error("termination requested (SIGINT/SIGTERM)")]
    TerminationRequested,
    #[error("run still has live endpoints: {alive:?}")]
    RunActive { alive: Vec<String> },
    /// A newer endpoint of the same peer joined the run (a network backend: the agent of
    /// a module that rejoined after its link dropped); this one is out of the run.
    #[error("{peer} (epoch {epoch}) was superseded by a newer endpoint of the same peer (epoch {by}); this one is out of the run")]
    Superseded { peer: Peer, epoch: u64, by: u64 },
    #[error("i/o error on {path}: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
}

impl TransportError {
    /// Whether the error says the peer `to` of a send is not (or no longer) there.
    pub fn is_absent_peer(&self) -> bool {
        matches!(
            self,
            TransportError::NotConnected { .. } | TransportError::PeerGone { .. }
        )
    }
}

/// One participant's view of the swarm: an inbox it waits on, and outboxes to
/// the peers it talks to.
pub trait Transport {
    fn me(&self) -> Peer;
    fn send_hot(&mut self, to: Peer, frame: &HotFrame) -> Result<(), TransportError>;
    fn send_ctrl(&mut self, to: Peer, bytes: &[u8]) -> Result<(), TransportError>;
    /// Non-blocking: the next message already delivered (with its sender), if any.
    fn try_recv(&mut self) -> Result<Option<Received>, TransportError>;
    /// Blocks without spinning until a message arrives or the timeout passes;
    /// `Ok(None)` on timeout.
    fn recv(&mut self, timeout: Duration) -> Result<Option<Received>, TransportError>;
    /// Waits (polling every few ms, at most `timeout`) until `to` has opened
    /// its endpoint; `Ok(false)` on timeout. For start-up: a send to a peer
    /// that has not opened yet fails with [`TransportError::NotConnected`].
    fn wait_connected(&mut self, to: Peer, timeout: Duration) -> Result<bool, TransportError>;
    /// Whether `peer` is alive as the backend can tell (its endpoint's owner lives;
    /// iceoryx2: its node; in memory: its endpoint is open). Cheap enough for a guard
    /// that asks every few hundred ms.
    fn peer_alive(&self, peer: Peer) -> Result<bool, TransportError>;
    /// Frees what the endpoints of dead peers left behind, so that a restarted peer
    /// can open its endpoint again (iceoryx2: the dead nodes' resources). Nothing to do
    /// for most backends.
    fn clear_dead_peers(&mut self) -> Result<(), TransportError> {
        Ok(())
    }
}

/// Which transport a swarm's processes talk over (`--transport`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum TransportKind {
    /// iceoryx2 shared memory: every process on one host.
    #[default]
    Iceoryx2,
    /// Zenoh over TCP (or TLS): processes on several hosts (crate `transport-zenoh`,
    /// in a build with the `zenoh` feature: [`NO_ZENOH`] says how).
    Zenoh,
}

impl TransportKind {
    pub fn name(self) -> &'static str {
        match self {
            TransportKind::Iceoryx2 => "iceoryx2",
            TransportKind::Zenoh => "zenoh",
        }
    }
}

impl fmt::Display for TransportKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for TransportKind {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "iceoryx2" => Ok(TransportKind::Iceoryx2),
            "zenoh" => Ok(TransportKind::Zenoh),
            other => Err(format!("unknown transport `{other}` (iceoryx2 or zenoh)")),
        }
    }
}

// Deadlines of the backends' blocking calls.

/// `now + timeout`, or `None` ("forever") if that is not representable.
pub fn deadline_after(timeout: Duration) -> Option<std::time::Instant> {
    std::time::Instant::now().checked_add(timeout)
}

/// Time left until `deadline` (`None` = forever), capped at one hour per
/// wait so OS timeouts never overflow.
pub fn remaining(deadline: Option<std::time::Instant>) -> Duration {
    remaining_at(deadline, std::time::Instant::now())
}

/// [`remaining`] as of `now` (a clock read the caller already made).
pub fn remaining_at(deadline: Option<std::time::Instant>, now: std::time::Instant) -> Duration {
    const MAX_WAIT: Duration = Duration::from_secs(3600);
    match deadline {
        Some(d) => d.saturating_duration_since(now).min(MAX_WAIT),
        None => MAX_WAIT,
    }
}

/// The world's side of the lattice-state broadcast.
pub trait StateBroadcast {
    /// Publishes one state snapshot (at most `max_ctrl_bytes`) to whoever
    /// watches. Never blocks on observers and succeeds when nobody watches.
    fn publish_state(&mut self, bytes: &[u8]) -> Result<(), TransportError>;
    /// Whether anyone may be watching: `false` lets the world skip encoding a snapshot
    /// nobody would read. `true` when the backend cannot tell.
    fn has_watchers(&self) -> bool {
        true
    }
}

/// An observer of the lattice-state broadcast. Lossy: a slow observer misses
/// intermediate states, it never slows the world down.
pub trait StateObserver {
    /// The next buffered state, if any (non-blocking).
    fn try_next(&mut self) -> Result<Option<Vec<u8>>, TransportError>;
    /// Blocks without spinning until a state arrives or the timeout passes.
    fn next(&mut self, timeout: Duration) -> Result<Option<Vec<u8>>, TransportError>;
    /// Drops everything buffered but the newest state and returns it.
    fn latest(&mut self) -> Result<Option<Vec<u8>>, TransportError> {
        let mut last = None;
        while let Some(s) = self.try_next()? {
            last = Some(s);
        }
        Ok(last)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn routing_rules() {
        let l = SwarmLayout::new("x", 3, 64);
        assert_eq!(
            l.destinations(Peer::Agent(1)),
            vec![Peer::World, Peer::Coordinator]
        );
        assert_eq!(
            l.destinations(Peer::World),
            vec![
                Peer::Coordinator,
                Peer::Agent(0),
                Peer::Agent(1),
                Peer::Agent(2)
            ]
        );
        assert_eq!(
            l.destinations(Peer::Coordinator),
            vec![Peer::World, Peer::Agent(0), Peer::Agent(1), Peer::Agent(2)]
        );
        assert_eq!(
            l.senders_to(Peer::Agent(0)),
            vec![Peer::World, Peer::Coordinator]
        );
        assert_eq!(l.senders_to(Peer::World).len(), 4);
        assert!(matches!(
            l.check_route(Peer::Agent(0), Peer::Agent(1)),
            Err(TransportError::NotRoutable { .. })
        ));
        assert!(matches!(
            l.check_route(Peer::World, Peer::Agent(3)),
            Err(TransportError::UnknownPeer { .. })
        ));
        assert_eq!(Peer::Agent(3).name(), "agent-3");
        // Mesh: agents reach each other too (never themselves).
        let m = SwarmLayout::new("x", 3, 64).with_routes(Routes::Mesh);
        assert_eq!(
            m.destinations(Peer::Agent(1)),
            vec![
                Peer::World,
                Peer::Coordinator,
                Peer::Agent(0),
                Peer::Agent(2)
            ]
        );
        assert_eq!(m.senders_to(Peer::Agent(0)).len(), 4);
        assert!(m.check_route(Peer::Agent(0), Peer::Agent(2)).is_ok());
        assert!(!m.may_send(Peer::Agent(0), Peer::Agent(0)));
        assert!(!m.may_send(Peer::Agent(0), Peer::Agent(3)));
    }

    #[test]
    fn hot_frame_layout() {
        assert_eq!(std::mem::size_of::<HotFrame>(), 32);
        assert_eq!(std::mem::align_of::<HotFrame>(), 8);
    }
}
