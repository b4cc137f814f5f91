//! Faulty peers: the real agent loop (`agent::node::Agent`) on a transport that
//! misbehaves as asked, for the tests only (as dora-rs tests faulty nodes). The
//! production `agent` binary knows nothing of faults. The same [`FaultyTransport`] serves
//! the `fault-agent` binary (a real process: a crash aborts it) and the in-process
//! protocol tests (an agent thread: a crash ends the thread).
//!
//! The faults ([`Fault`], written as `--fault SPEC` or `--agent-misbehave MODULE=SPEC`):
//! `none`; `crash-at:K` (crash at episode K's first turn); `hang-at:K` (stop answering
//! at episode K); `garbage` (undecodable control messages to the coordinator and the
//! world, and out-of-range frames, besides the real ones); `claim-id:J` (an action in
//! module J's name before its own); `claim-id-late:J` (the same right after its own, so
//! the forged frame waits in the world's queue for module J's turn); `flood:K` (after each
//! own action K bogus frames: stale steps, other modules' names, duplicates; also in
//! asynchronous episodes); `forge-ctrl:J` (every turn, an order to the world in the
//! coordinator's name to make module J inert); `forge-counts:J` (pooled: at each episode's
//! end its counters in module J's name before its own); `old-protocol` (its hello in
//! protocol version 1); `vanish-at:K` (right after its own first action of episode K its
//! endpoint disappears, while a thread's node lives on until it is killed: the transport
//! knows of the death before the coordinator's watch does, as when a remote agent's link
//! drops; in a process it is a crash).

use shared::messages::agent_to_coordinator::AgentToCoordinator;
use shared::messages::agent_to_world::{AgentToWorld, Plan, Table};
use shared::messages::coordinator_to_world::CoordinatorToWorld;
use shared::messages::world_to_agent::WorldToAgent;
use shared::messages::{decode, encode, kind, Direction, PROTOCOL_VERSION};
use shared::transport::{HotFrame, Incoming, Peer, Received, Transport, TransportError};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// A fault a test asks an agent for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Fault {
    None,
    CrashAt(u32),
    HangAt(u32),
    Garbage,
    ClaimId(u32),
    ClaimIdLate(u32),
    Flood(u32),
    ForgeCtrl(u32),
    ForgeCounts(u32),
    OldProtocol,
    /// Learning by agreement: crash when about to send its second round's message of
    /// episode K or later (mid-agreement; its neighbours have its first).
    CrashAgreeing(u32),
    /// Right after its own first action of episode K or later, its endpoint disappears;
    /// on a thread the node's end is not reported until the coordinator kills it.
    VanishAt(u32),
}

/// A fault spec that is not one.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum FaultError {
    #[error("unknown fault `{0}` (known: none, crash-at:K, hang-at:K, garbage, claim-id:J, claim-id-late:J, flood:K, forge-ctrl:J, forge-counts:J, old-protocol, crash-agreeing:K, vanish-at:K)")]
    Unknown(String),
    #[error("fault `{0}` needs a number after `:` (e.g. `{0}:3`)")]
    MissingNumber(String),
    #[error("fault `{what}`: `{arg}` is not a number")]
    BadNumber { what: String, arg: String },
    #[error("fault `{0}` takes no argument")]
    UnexpectedArgument(String),
}

impl std::str::FromStr for Fault {
    type Err = FaultError;

    fn from_str(spec: &str) -> Result<Fault, FaultError> {
        let (what, arg) = match spec.split_once(':') {
            Some((w, a)) => (w, Some(a)),
            None => (spec, None),
        };
        let number = || -> Result<u32, FaultError> {
            let a = arg.ok_or_else(|| FaultError::MissingNumber(what.to_string()))?;
            a.parse().map_err(|_| FaultError::BadNumber {
                what: what.to_string(),
                arg: a.to_string(),
            })
        };
        let bare = |f: Fault| -> Result<Fault, FaultError> {
            match arg {
                None => Ok(f),
                Some(_) => Err(FaultError::UnexpectedArgument(what.to_string())),
            }
        };
        match what {
            "none" => bare(Fault::None),
            "garbage" => bare(Fault::Garbage),
            "old-protocol" => bare(Fault::OldProtocol),
            "crash-at" => Ok(Fault::CrashAt(number()?)),
            "hang-at" => Ok(Fault::HangAt(number()?)),
            "claim-id" => Ok(Fault::ClaimId(number()?)),
            "claim-id-late" => Ok(Fault::ClaimIdLate(number()?)),
            "flood" => Ok(Fault::Flood(number()?)),
            "forge-ctrl" => Ok(Fault::ForgeCtrl(number()?)),
            "forge-counts" => Ok(Fault::ForgeCounts(number()?)),
            "crash-agreeing" => Ok(Fault::CrashAgreeing(number()?)),
            "vanish-at" => Ok(Fault::VanishAt(number()?)),
            _ => Err(FaultError::Unknown(spec.to_string())),
        }
    }
}

/// Where the faulty agent lives, which decides what a crash or a hang is.
#[derive(Clone, Debug)]
pub enum Host {
    /// Its own process: a crash aborts it, a hang sleeps until it is killed.
    Process,
    /// A thread of the test: a crash ends the agent loop with an error (its endpoint
    /// closes, as a dead process's would); a hang blocks until `killed` is set.
    Thread { killed: Arc<AtomicBool> },
}

/// A transport that makes its agent misbehave as `fault` says, around the real one.
pub struct FaultyTransport<T> {
    inner: T,
    fault: Fault,
    agents: u32,
    host: Host,
}

impl<T: Transport> FaultyTransport<T> {
    /// Agent endpoint `inner` of a swarm of `agents` agents, misbehaving as `fault` says.
    pub fn new(inner: T, fault: Fault, agents: u32, host: Host) -> Self {
        FaultyTransport {
            inner,
            fault,
            agents,
            host,
        }
    }

    fn me(&self) -> u32 {
        match self.inner.me() {
            Peer::Agent(i) => i,
            _ => u32::MAX,
        }
    }

    /// A thread's agent that was killed: every use of its transport fails from now on, as
    /// a killed process's would.
    fn alive(&self) -> Result<(), TransportError> {
        match &self.host {
            Host::Thread { killed } if killed.load(Ordering::SeqCst) => {
                Err(TransportError::Receive {
                    what: "the test's agent thread".into(),
                    source: "killed".into(),
                })
            }
            _ => Ok(()),
        }
    }

    fn crash(&self) -> TransportError {
        self.end_loop("crashing", "crashed as asked (crash-at)")
    }

    /// The endpoint goes (the agent loop ends and drops it); on a thread the node waits
    /// to be killed before it reports its end (`threads.rs`).
    fn vanish(&self) -> TransportError {
        self.end_loop("vanishing", "vanished as asked (vanish-at)")
    }

    /// Ends the agent: a process aborts; a thread's loop ends with an error saying `why`.
    fn end_loop(&self, doing: &str, why: &'static str) -> TransportError {
        tracing::warn!(module = self.me(), "misbehave: {doing}");
        match self.host {
            Host::Process => std::process::abort(),
            Host::Thread { .. } => TransportError::Receive {
                what: "the test's faulty peer".into(),
                source: why.into(),
            },
        }
    }

    fn hang(&self) -> TransportError {
        tracing::warn!(module = self.me(), "misbehave: hanging");
        match &self.host {
            Host::Process => loop {
                std::thread::sleep(Duration::from_secs(1));
            },
            Host::Thread { killed } => {
                while !killed.load(Ordering::SeqCst) {
                    std::thread::sleep(Duration::from_millis(5));
                }
                TransportError::Receive {
                    what: "the test's faulty peer".into(),
                    source: "killed while hanging (hang-at)".into(),
                }
            }
        }
    }

    /// Misbehaviour at a turn of episode `e` (step `step`; 0 at an asynchronous start),
    /// before the agent acts.
    fn at_turn(&mut self, e: u32, step: u32) -> Result<(), TransportError> {
        let me = self.me();
        match self.fault {
            Fault::CrashAt(k) if e >= k => return Err(self.crash()),
            Fault::HangAt(k) if e >= k => return Err(self.hang()),
            Fault::Garbage => {
                // A control message of this protocol version whose body does not decode.
                let mut g = vec![Direction::AgentToCoordinator as u8];
                g.extend_from_slice(&PROTOCOL_VERSION.to_le_bytes());
                g.extend_from_slice(&[0xff; 5]);
                self.inner.send_ctrl(Peer::Coordinator, &g)?;
                // Undecodable control bytes to the world too.
                let mut w = vec![Direction::CoordinatorToWorld as u8];
                w.extend_from_slice(&PROTOCOL_VERSION.to_le_bytes());
                w.extend_from_slice(&[0xff; 3]);
                self.inner.send_ctrl(Peer::World, &w)?;
                // a plan with an action out of range
                self.inner.send_hot(Peer::World, &plan(me, e, step, 15))?;
                let mut f = plan(me, e, step, 0);
                f.module = u32::MAX; // a module out of range
                self.inner.send_hot(Peer::World, &f)?;
                f.kind = 99; // an unknown kind
                self.inner.send_hot(Peer::World, &f)?;
            }
            Fault::ForgeCtrl(k) if k != me => {
                let order = CoordinatorToWorld::SetInert {
                    module: k,
                    inert: true,
                };
                self.inner
                    .send_ctrl(Peer::World, &encode(Direction::CoordinatorToWorld, &order))?;
            }
            Fault::ClaimId(k) if k != me => {
                self.inner.send_hot(Peer::World, &plan(k, e, step, 2))?;
            }
            _ => {}
        }
        Ok(())
    }

    /// Misbehaviour just before the agent sends its table `t` (planned rounds): the same
    /// table in another module's name (`ClaimId`), or misshapen and undecodable ones
    /// (`Garbage`). The world refuses them all and takes the real one.
    fn before_table(&mut self, t: &Table) -> Result<(), TransportError> {
        let mut bad = Vec::new();
        match self.fault {
            Fault::ClaimId(k) if k != self.me() => bad.push(Table {
                module: k,
                ..t.clone()
            }),
            Fault::Garbage => {
                bad.push(Table {
                    rounds: t.rounds + 1,
                    ..t.clone()
                });
                bad.push(Table {
                    views: Vec::new(),
                    actions: Vec::new(),
                    ..t.clone()
                });
                let mut v = vec![Direction::AgentToWorld as u8];
                v.extend_from_slice(&PROTOCOL_VERSION.to_le_bytes());
                v.extend_from_slice(&[0xff; 4]);
                self.inner.send_ctrl(Peer::World, &v)?;
            }
            _ => {}
        }
        for b in bad {
            self.inner
                .send_ctrl(Peer::World, &encode(Direction::AgentToWorld, &b))?;
        }
        Ok(())
    }

    /// Misbehaviour right after the agent's own synchronous action `action` for
    /// (`e`, `step`).
    fn after_act(&mut self, e: u32, step: u32, action: u8) -> Result<(), TransportError> {
        let (me, agents) = (self.me(), self.agents);
        match self.fault {
            Fault::VanishAt(k) if e >= k => return Err(self.vanish()),
            Fault::ClaimIdLate(k) if k != me && k < agents => {
                self.inner.send_hot(Peer::World, &plan(k, e, step, 2))?;
            }
            Fault::Flood(k) => {
                for i in 0..k {
                    let f = match i % 3 {
                        // a stale step of its own
                        0 => plan(me, e, step.wrapping_sub(1 + i % 7), action),
                        // the current step in another module's name
                        1 if agents > 1 => plan((me + 1 + i % (agents - 1)) % agents, e, step, 2),
                        // a duplicate of its own action
                        _ => plan(me, e, step, action),
                    };
                    // A send refused after the transport's send timeout (the world's inbox
                    // stayed full) ends this agent with that error: the coordinator then
                    // takes it for failed (restart / inert / abort).
                    self.inner.send_hot(Peer::World, &f)?;
                }
            }
            _ => {}
        }
        Ok(())
    }

    /// Misbehaviour right after the agent's own asynchronous action `seq`: K bogus frames
    /// (duplicates, stale observations, observations and actions in other modules' names).
    fn after_async_act(&mut self, e: u32, seq: u32, action: u8) -> Result<(), TransportError> {
        if matches!(self.fault, Fault::VanishAt(k) if e >= k) {
            return Err(self.vanish());
        }
        let Fault::Flood(k) = self.fault else {
            return Ok(());
        };
        let (me, agents) = (self.me(), self.agents);
        for i in 0..k {
            let other = if agents > 1 {
                (me + 1 + i % (agents - 1)) % agents
            } else {
                me
            };
            let f = match i % 4 {
                0 => AgentToWorld::ActAsync {
                    module: me,
                    episode: e,
                    seq,
                    action,
                },
                1 => AgentToWorld::Observe {
                    module: me,
                    episode: e,
                    seq: seq.wrapping_sub(1 + i % 5),
                },
                2 => AgentToWorld::Observe {
                    module: other,
                    episode: e,
                    seq,
                },
                _ => AgentToWorld::ActAsync {
                    module: other,
                    episode: e,
                    seq,
                    action: 2,
                },
            };
            self.inner.send_hot(Peer::World, &f.encode())?;
        }
        Ok(())
    }

    /// Looks at a message on its way to the agent.
    fn incoming(&mut self, msg: Option<Received>) -> Result<Option<Received>, TransportError> {
        if let Some(Received {
            msg: Incoming::Hot(f),
            ..
        }) = &msg
        {
            match WorldToAgent::decode(f) {
                Ok(WorldToAgent::Look {
                    module,
                    episode,
                    step,
                    ..
                }) if module == self.me() => self.at_turn(episode, step)?,
                Ok(WorldToAgent::Start {
                    module, episode, ..
                }) if module == self.me() => self.at_turn(episode, 0)?,
                _ => {}
            }
        }
        Ok(msg)
    }
}

/// A one-action plan for round `step` (a turn's answer with a horizon of one round).
fn plan(module: u32, episode: u32, step: u32, action: u8) -> HotFrame {
    AgentToWorld::Plan {
        module,
        episode,
        step,
        plan: Plan::new(&[action]).expect("an action below 16"),
    }
    .encode()
}

impl<T: Transport> Transport for FaultyTransport<T> {
    fn me(&self) -> Peer {
        self.inner.me()
    }

    fn send_hot(&mut self, to: Peer, frame: &HotFrame) -> Result<(), TransportError> {
        self.alive()?;
        self.inner.send_hot(to, frame)?;
        if to == Peer::World && frame.kind == kind::PLAN && frame.module == self.me() {
            // a plan's first action: the turn's
            self.after_act(frame.episode, frame.step, (frame.a & 0xF) as u8)?;
        }
        if to == Peer::World && frame.kind == kind::ACT && frame.module == self.me() {
            self.after_async_act(frame.episode, frame.step, frame.a as u8)?;
        }
        Ok(())
    }

    fn send_ctrl(&mut self, to: Peer, bytes: &[u8]) -> Result<(), TransportError> {
        self.alive()?;
        let me = self.me();
        if to == Peer::World {
            if let Ok(t) = decode::<Table>(Direction::AgentToWorld, bytes) {
                self.before_table(&t)?;
                self.inner.send_ctrl(to, bytes)?;
                // a table's first action: the turn's (the looked-at view's may differ)
                let first = t.actions.first().copied().unwrap_or(0);
                return self.after_act(t.episode, t.from, first);
            }
        }
        if let (Fault::CrashAgreeing(k), Peer::Agent(_)) = (self.fault, to) {
            use shared::messages::agent_to_agent::AgentToAgent;
            if let Ok(AgentToAgent::Agree(m)) = decode(Direction::AgentToAgent, bytes) {
                if m.episode >= k && m.round >= 1 {
                    return Err(self.crash());
                }
            }
        }
        if to == Peer::Coordinator {
            match decode::<AgentToCoordinator>(Direction::AgentToCoordinator, bytes) {
                Ok(AgentToCoordinator::Hello { .. }) if self.fault == Fault::OldProtocol => {
                    // Speak as a build of protocol version 1 would.
                    let mut old = bytes.to_vec();
                    old[1..3].copy_from_slice(&1u16.to_le_bytes());
                    return self.inner.send_ctrl(to, &old);
                }
                Ok(AgentToCoordinator::Counts {
                    episode, counts, ..
                }) => {
                    if let Fault::ForgeCounts(j) = self.fault {
                        if j != me {
                            // My counters in module j's name, first.
                            let forged = AgentToCoordinator::Counts {
                                module: j,
                                episode,
                                counts,
                            };
                            self.inner
                                .send_ctrl(to, &encode(Direction::AgentToCoordinator, &forged))?;
                        }
                    }
                }
                _ => {}
            }
        }
        self.inner.send_ctrl(to, bytes)
    }

    fn try_recv(&mut self) -> Result<Option<Received>, TransportError> {
        self.alive()?;
        let m = self.inner.try_recv()?;
        self.incoming(m)
    }

    fn recv(&mut self, timeout: Duration) -> Result<Option<Received>, TransportError> {
        self.alive()?;
        // A killed thread must notice within a few ms even while it waits.
        let slice = match self.host {
            Host::Thread { .. } => timeout.min(Duration::from_millis(20)),
            Host::Process => timeout,
        };
        let m = self.inner.recv(slice)?;
        self.incoming(m)
    }

    fn wait_connected(&mut self, to: Peer, timeout: Duration) -> Result<bool, TransportError> {
        self.inner.wait_connected(to, timeout)
    }

    fn peer_alive(&self, peer: Peer) -> Result<bool, TransportError> {
        self.inner.peer_alive(peer)
    }

    fn clear_dead_peers(&mut self) -> Result<(), TransportError> {
        self.inner.clear_dead_peers()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fault_specs_parse_and_bad_ones_are_refused() {
        assert_eq!("crash-at:15".parse(), Ok(Fault::CrashAt(15)));
        assert_eq!("vanish-at:2".parse(), Ok(Fault::VanishAt(2)));
        assert_eq!("flood:200".parse(), Ok(Fault::Flood(200)));
        assert_eq!("garbage".parse(), Ok(Fault::Garbage));
        assert_eq!("none".parse(), Ok(Fault::None));
        // `crash-at:x` used to crash at episode 0.
        assert!(matches!(
            "crash-at:x".parse::<Fault>(),
            Err(FaultError::BadNumber { .. })
        ));
        assert!(matches!(
            "crash-at".parse::<Fault>(),
            Err(FaultError::MissingNumber(_))
        ));
        assert!(matches!(
            "garbage:3".parse::<Fault>(),
            Err(FaultError::UnexpectedArgument(_))
        ));
        assert!(matches!(
            "crash-now".parse::<Fault>(),
            Err(FaultError::Unknown(_))
        ));
    }
}
