//! The agent's side of the protocol, over any transport: one module's learner answering
//! the world's looks (synchronous, `rounds.rs`) or acting on its own clock (asynchronous,
//! `clock.rs`), learning at each episode's end as the coordinator says (`learning.rs`) or
//! by agreement with its face neighbours (`agreement.rs`).
//!
//! In a synchronous episode the world sends a `Look` when the module sees a view it has
//! no plan for: the view, the rounds a plan may cover and whether a table may answer. The
//! agent draws one uniform per round to come, in round order (the engine's draws), and
//! answers with a `Plan` of its actions under that view or a `Table` of its plans for
//! every view it knows; it counts each round's final choice at the episode's end (with
//! tables, under the views the world reports in `Played`). With `--rounds turns` every
//! look has a horizon of one round and no table: one draw and one action per turn.
//!
//! The `agent` binary opens the iceoryx2 transport and hands it to [`Agent::new`]; the
//! protocol tests hand it an in-memory endpoint on a thread (and the tests' faulty peers
//! wrap the transport to misbehave).

mod agreement;
mod clock;
mod learning;
mod rounds;

use crate::{AnyPolicy, Learner};
use shared::config::RunConfig;
use shared::guard::ParentWatch;
use shared::messages::agent_to_coordinator::AgentToCoordinator;
use shared::messages::coordinator_to_agent::CoordinatorToAgent;
use shared::messages::world_to_agent::WorldToAgent;
use shared::messages::{decode, direction_of, encode, DecodeError, Direction};
use shared::policy_file::PolicyFileError;
use shared::rng::{self, Pcg64Mcg, Stream};
use shared::transport::{Incoming, Peer, Received, Transport, TransportError};
use std::time::{Duration, Instant};

pub use clock::clock_wait;

/// How the agent waits and watches.
#[derive(Clone, Copy, Debug)]
pub struct AgentOptions {
    /// Exit when the coordinator or the world-server has been gone this long.
    pub orphan_timeout: Duration,
    /// How long to wait for the coordinator's endpoint at start-up.
    pub coordinator_wait: Duration,
    /// The coordinator as this process's parent, if it is.
    pub parent: ParentWatch,
}

impl Default for AgentOptions {
    fn default() -> Self {
        AgentOptions {
            orphan_timeout: Duration::from_millis(2000),
            coordinator_wait: Duration::from_secs(20),
            parent: ParentWatch::none(),
        }
    }
}

/// Why an agent stopped.
#[derive(Debug, thiserror::Error)]
pub enum AgentError {
    #[error(transparent)]
    Transport(#[from] TransportError),
    #[error("the coordinator is not there (waited {0:?} for its endpoint)")]
    NoCoordinator(Duration),
    #[error("orphaned: the coordinator went away")]
    OrphanedParent,
    #[error("orphaned: the coordinator or the world-server went away")]
    Orphaned,
    #[error("orphaned: the world-server went away mid-episode")]
    WorldGone,
    #[error("bad control message from the coordinator: {0}")]
    BadControl(DecodeError),
    #[error("shut down mid-episode")]
    ShutDownMidEpisode,
    #[error("pooled counters of episode {episode} refused: {why}")]
    BadCounts {
        episode: u32,
        why: crate::counts::CountsError,
    },
    #[error("observation {0} out of range")]
    ObservationOutOfRange(u32),
    #[error(transparent)]
    Policy(#[from] PolicyFileError),
    #[error("the restored generator state is not one")]
    BadRng,
}

/// One module's agent on transport `T`.
pub struct Agent<T> {
    t: T,
    cfg: RunConfig,
    me: u32,
    opts: AgentOptions,
    learner: Learner,
    /// The module's own stream (its action choices, as in the engine).
    rng: Pcg64Mcg,
    /// The stream of its clock's jitter (asynchronous episodes).
    clock: Pcg64Mcg,
    /// The episode under way (or the last one).
    episode: Option<u32>,
    /// How many of its actions the world reported as executed in the last asynchronous
    /// episode.
    moved: u64,
    welcomed: bool,
    /// The coordinator's messages that came during an asynchronous episode (its
    /// `EpisodeEnd` may overtake the world's last frame), taken once it is over.
    deferred: Vec<CoordinatorToAgent>,
    /// Learning by agreement: the session with the neighbours (`agreement.rs`).
    agreement: agreement::AgreementState,
    /// Synchronous rounds: the episode's draws and choices, not counted yet, and the
    /// views the module saw, for its tables (`rounds.rs`).
    rounds: rounds::Rounds,
}

impl<T: Transport> Agent<T> {
    /// The agent of module `me` of run `cfg` on endpoint `t` (opened as
    /// `Peer::Agent(me)`), starting from `policy`.
    pub fn new(t: T, cfg: RunConfig, me: u32, policy: AnyPolicy, opts: AgentOptions) -> Agent<T> {
        let beta0 = cfg.beta.at(0, cfg.episodes);
        Agent {
            learner: Learner::new(policy, cfg.alpha, beta0),
            rng: rng::stream(cfg.seed, Stream::Module(me)),
            clock: rng::stream(cfg.seed, Stream::Aux(0x434C_4F43_0000_0000 | u64::from(me))),
            t,
            cfg,
            me,
            opts,
            episode: None,
            moved: 0,
            welcomed: false,
            deferred: Vec::new(),
            agreement: Default::default(),
            rounds: Default::default(),
        }
    }

    /// This agent with its module's random stream in state `state`
    /// (`shared::rng::save_state`; an agent that joins a run from another host gets it over
    /// the wire); `None` if the bytes are not a stream's state.
    pub fn with_stream(mut self, state: &[u8]) -> Option<Agent<T>> {
        self.rng = rng::load_state(state)?;
        Some(self)
    }

    /// Says hello to the coordinator and serves until it says `Shutdown`.
    pub fn run(mut self) -> Result<(), AgentError> {
        if !self
            .t
            .wait_connected(Peer::Coordinator, self.opts.coordinator_wait)?
        {
            return Err(AgentError::NoCoordinator(self.opts.coordinator_wait));
        }
        self.tell_coordinator(&AgentToCoordinator::Hello {
            module: self.me,
            pid: std::process::id(),
        })?;
        let mut last_heard = Instant::now();
        let mut last_check = Instant::now();
        let orphan = self.opts.orphan_timeout;
        loop {
            // An agent the coordinator started sleeps in the kernel between messages; it
            // wakes once per `orphan` to look at its parent id (a fallback: the kernel's
            // parent-death signal ends it first). Learning by agreement wakes more often
            // to find neighbours that stall.
            let wait = if self.agreeing() {
                Duration::from_millis(100)
            } else if self.opts.parent.is_supervised() {
                orphan.max(Duration::from_millis(100))
            } else {
                Duration::from_millis(500)
            };
            let Some(Received { from, msg }) = self.t.recv(wait)? else {
                self.agreement_idle()?;
                // Orphan guard. A coordinator that is this process's parent is gone when
                // the parent id changes, which one system call tells; such an agent asks
                // nothing else (the coordinator watches the world-server and stops the
                // run's processes when it dies: shared::guard). An agent with no parent to
                // watch (started by hand) asks the transport's liveness, which costs more
                // (iceoryx2: a scan of the run's nodes), only after `orphan` of silence
                // and then at most every 5 x `orphan`. Before the first turn the
                // world-server may still be starting.
                if self.opts.parent.gone() {
                    tracing::warn!(
                        module = self.me,
                        "the coordinator (parent process) is gone; exiting"
                    );
                    return Err(AgentError::OrphanedParent);
                }
                if self.opts.parent.is_supervised()
                    || last_heard.elapsed() <= orphan
                    || last_check.elapsed() < orphan * 5
                {
                    continue;
                }
                last_check = Instant::now();
                let world_gone = self.episode.is_some() && !self.t.peer_alive(Peer::World)?;
                if world_gone || !self.t.peer_alive(Peer::Coordinator)? {
                    tracing::warn!(
                        module = self.me,
                        "coordinator or world-server gone; exiting"
                    );
                    return Err(AgentError::Orphaned);
                }
                continue;
            };
            last_heard = Instant::now();
            match msg {
                Incoming::Hot(f) => match WorldToAgent::decode(&f) {
                    Ok(m) => self.on_world(m)?,
                    Err(e) => {
                        tracing::warn!(module = self.me, error = %e, "undecodable frame; ignored")
                    }
                },
                Incoming::Ctrl(bytes)
                    if direction_of(&bytes) == Some(Direction::AgentToAgent as u8) =>
                {
                    self.on_agent_message(from, &bytes)?
                }
                Incoming::Ctrl(bytes)
                    if direction_of(&bytes) == Some(Direction::WorldToAgent as u8) =>
                {
                    self.on_played(from, &bytes)?
                }
                Incoming::Ctrl(_) if matches!(from, Peer::Agent(_)) => {
                    tracing::warn!(
                        module = self.me,
                        "an agent's message for the coordinator's direction; ignored"
                    )
                }
                Incoming::Ctrl(bytes) => {
                    let m: CoordinatorToAgent = decode(Direction::CoordinatorToAgent, &bytes)
                        .map_err(AgentError::BadControl)?;
                    if m == CoordinatorToAgent::Shutdown {
                        tracing::debug!(module = self.me, welcomed = self.welcomed, "shutdown");
                        return Ok(());
                    }
                    self.on_coordinator(m)?;
                }
            }
        }
    }

    /// A frame from the world: a synchronous look, an asynchronous start, a contact.
    fn on_world(&mut self, m: WorldToAgent) -> Result<(), AgentError> {
        match m {
            WorldToAgent::Look {
                module,
                episode,
                step,
                observation,
                beta,
                horizon,
                tables,
            } if self.mine(module, observation) => {
                self.on_look(episode, step, observation, beta, horizon, tables)?
            }
            WorldToAgent::Start {
                module,
                episode,
                steps,
                beta,
            } if module == self.me => {
                self.learner.begin_episode(beta);
                self.episode = Some(episode);
                self.moved = self.run_async_episode(episode, steps)?;
                // What the coordinator said before the episode was over, in its order.
                for m in std::mem::take(&mut self.deferred) {
                    self.on_coordinator(m)?;
                }
            }
            WorldToAgent::Contact {
                module,
                episode,
                displacement,
                neighbours,
            } if module == self.me && self.cfg.learning == shared::config::Learning::Agreement => {
                self.on_contact(episode, displacement, neighbours)?
            }
            other => tracing::warn!(module = self.me, ?other, "unexpected frame; ignored"),
        }
        Ok(())
    }

    /// Whether a frame naming `module` and `observation` is for this agent and in range.
    fn mine(&self, module: u32, observation: u32) -> bool {
        module == self.me && (observation as usize) < self.cfg.observation.count()
    }

    fn tell_coordinator(&mut self, msg: &AgentToCoordinator) -> Result<(), TransportError> {
        self.t.send_ctrl(
            Peer::Coordinator,
            &encode(Direction::AgentToCoordinator, msg),
        )
    }

    /// The answer to a heartbeat.
    fn pong(&mut self, nonce: u64) -> Result<(), TransportError> {
        self.tell_coordinator(&AgentToCoordinator::Pong {
            module: self.me,
            nonce,
        })
    }
}
