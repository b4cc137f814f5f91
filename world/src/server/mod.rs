//! The world-server's side of the protocol, over any transport: owns the lattice (the
//! episode core, [`crate::episode`]) and plays synchronous episodes in rounds
//! (`rounds.rs`) or applies requests in arrival order (asynchronous, `asynchronous.rs`),
//! takes orders from the coordinator only (`control.rs`), refuses and counts what it must
//! not take (`refusals.rs`), tells each module its contacts for learning by agreement
//! (`contact.rs`), and publishes the lattice after every round for observers.
//!
//! A synchronous round is played in the seeded random order of the episode core, each
//! module observing just before its own turn. At a module's turn the world takes the
//! action the module planned for this round under what it sees now; without such a plan
//! it sends a `Look` (the module's view, the rounds a plan may cover, whether a table may
//! answer) and waits for the `Plan` (a hot frame) or the `Table` (a control message: the
//! plans of every view the module knows) that answers it. `--rounds plans` (the default)
//! plans up to [`shared::messages::PLAN_ROUNDS`] rounds ahead with tables; `--rounds
//! turns` is the same protocol with a horizon of one round and no table: a look and a
//! one-action plan at every turn, one frame each way. Both give the engine's curve, draw
//! for draw.
//!
//! The `world-server` binary opens the iceoryx2 transport and hands it to [`World::new`];
//! the protocol tests hand it an in-memory endpoint on a thread.

/// Counts a refused request and logs it: at `warn` for the first
/// [`refusals::LOUD_REFUSALS`] of an episode, at `debug` after that (a flood must not
/// turn into a flood of log lines); each episode with refusals ends with a `warn` summary.
macro_rules! refuse {
    ($w:expr, $($arg:tt)+) => {{
        if $w.count_refusal() {
            tracing::warn!($($arg)+)
        } else {
            tracing::debug!($($arg)+)
        }
    }};
}

mod asynchronous;
mod contact;
mod control;
mod refusals;
mod rounds;

pub use rounds::RoundProtocol;

use crate::episode::{EpisodeCore, Rules};
use shared::config::{Execution, RunConfig};
use shared::guard::ParentWatch;
use shared::messages::coordinator_to_world::CoordinatorToWorld;
use shared::messages::world_to_agent::WorldToAgent;
use shared::messages::world_to_coordinator::{EpisodeDone, WorldToCoordinator};
use shared::messages::{decode, encode, DecodeError, Direction};
use shared::transport::{Incoming, Peer, Received, StateBroadcast, Transport, TransportError};
use std::time::{Duration, Instant};

/// A lattice snapshot as published to observers (bincode): episode, step (rounds done),
/// positions, and the sum of the modules' x at the episode's start (so the reward so far
/// is `(sum of x now - start_sum_x) / modules`).
#[derive(serde::Serialize, serde::Deserialize, Debug, Clone, PartialEq)]
pub struct StateFrame {
    pub episode: u32,
    pub step: u32,
    pub modules: Vec<(i32, i32)>,
    pub obstacles: Vec<(i32, i32)>,
    pub start_sum_x: i64,
}

/// How the world-server waits and watches.
#[derive(Clone, Copy, Debug)]
pub struct WorldOptions {
    /// Report an agent that has not answered its turn for this long.
    pub turn_timeout: Duration,
    /// How long to wait for the coordinator's endpoint at start-up.
    pub coordinator_wait: Duration,
    /// The coordinator as this process's parent, if it is.
    pub parent: ParentWatch,
    /// How far ahead synchronous rounds are planned (the curve is the same either way).
    pub rounds: RoundProtocol,
}

impl Default for WorldOptions {
    fn default() -> Self {
        WorldOptions {
            turn_timeout: Duration::from_millis(5000),
            coordinator_wait: Duration::from_secs(20),
            parent: ParentWatch::none(),
            rounds: RoundProtocol::default(),
        }
    }
}

/// Why the world-server stopped.
#[derive(Debug, thiserror::Error)]
pub enum WorldError {
    #[error(transparent)]
    Transport(#[from] TransportError),
    #[error(transparent)]
    Robot(#[from] crate::format::RobotError),
    #[error("the coordinator is not there (waited {0:?} for its endpoint)")]
    NoCoordinator(Duration),
    #[error("orphaned: the coordinator (parent process) went away")]
    OrphanedParent,
    #[error("orphaned: the coordinator went away")]
    Orphaned,
    #[error("bad control message from the coordinator: {0}")]
    BadControl(DecodeError),
    #[error("episode {episode} asks for {asked} modules, this world has {here}")]
    WrongSize { episode: u32, asked: u32, here: u32 },
    #[error("shut down by the coordinator mid-episode")]
    ShutDownMidEpisode,
    #[error("agent {module} did not act in episode {episode} step {step} within {timeout:?} ({})", if *.alive { "alive but silent" } else { "its process is gone" })]
    AgentSilent {
        module: u32,
        episode: u32,
        step: u32,
        timeout: Duration,
        alive: bool,
    },
    #[error("asynchronous episode {episode}: no request from {silent:?} for {patience:?} and the coordinator is gone")]
    SilentWithoutCoordinator {
        episode: u32,
        silent: Vec<u32>,
        patience: Duration,
    },
    #[error("episode {0} ended with the robot broken apart: a bug in the rules")]
    Broken(u32),
    #[error("the coordinator sent a generator state that is not one")]
    BadRng,
}

/// The world-server of one run on transport `T`.
pub struct World<T> {
    cfg: RunConfig,
    /// The lattice, the turn order's stream, the inert modules, the episode's accounting.
    core: EpisodeCore,
    t: T,
    opts: WorldOptions,
    /// Requests the world refused (wrong id, wrong sender, wrong turn, bad action).
    refused: u64,
    /// Refusals since the current episode (or the gap before it) began.
    refused_now: u64,
    /// Agents of the swarm (an IGAPS stage may use fewer).
    agents: u32,
    /// The synchronous rounds: the modules' plans, the look awaited, what rounds cost.
    rounds: rounds::Rounds,
}

impl<T: Transport + StateBroadcast> World<T> {
    /// The world of run `cfg` on endpoint `t` (opened as [`Peer::World`]), on the robot
    /// the configuration describes.
    pub fn new(t: T, cfg: RunConfig, opts: WorldOptions) -> Result<World<T>, WorldError> {
        let initial = crate::format::initial_lattice(&cfg.robot)?;
        let agents = initial.module_count() as u32;
        Ok(World {
            core: EpisodeCore::new(Rules::of(&cfg), initial, cfg.seed),
            t,
            opts,
            refused: 0,
            refused_now: 0,
            agents,
            cfg,
            rounds: Default::default(),
        })
    }

    /// Modules of the robot (the swarm's agents).
    pub fn modules(&self) -> u32 {
        self.agents
    }

    /// Whether the coordinator is there: for a world-server the coordinator started, its
    /// parent id tells (one system call); otherwise the transport's liveness (iceoryx2: a
    /// scan of the run's nodes, which grows with N: shared::guard).
    pub(super) fn coordinator_alive(&self) -> Result<bool, WorldError> {
        if self.opts.parent.is_supervised() {
            return Ok(!self.opts.parent.gone());
        }
        Ok(self.t.peer_alive(Peer::Coordinator)?)
    }

    /// Says hello to the coordinator and serves episodes until it says `Shutdown`.
    pub fn serve(mut self) -> Result<(), WorldError> {
        if !self
            .t
            .wait_connected(Peer::Coordinator, self.opts.coordinator_wait)?
        {
            return Err(WorldError::NoCoordinator(self.opts.coordinator_wait));
        }
        self.tell_coordinator(&WorldToCoordinator::Hello {
            pid: std::process::id(),
            modules: self.agents,
        })?;
        let mut last_check = Instant::now();
        loop {
            let Some(Received { from, msg }) = self.t.recv(Duration::from_millis(500))? else {
                // Between episodes: is the coordinator still there? The parent id tells
                // at the cost of one system call; the transport's liveness (iceoryx2: a
                // directory scan) only every 10 s, for a coordinator that is not our
                // parent.
                if self.opts.parent.gone() {
                    return Err(WorldError::OrphanedParent);
                }
                if self.opts.parent.is_supervised()
                    || last_check.elapsed() < Duration::from_secs(10)
                {
                    continue;
                }
                last_check = Instant::now();
                if !self.t.peer_alive(Peer::Coordinator)? {
                    return Err(WorldError::Orphaned);
                }
                continue;
            };
            match msg {
                Incoming::Ctrl(_) if !self.sent_by_the_coordinator(from) => {}
                Incoming::Ctrl(bytes) => {
                    let order = decode::<CoordinatorToWorld>(Direction::CoordinatorToWorld, &bytes)
                        .map_err(WorldError::BadControl)?;
                    match order {
                        CoordinatorToWorld::Welcome => {}
                        CoordinatorToWorld::RunEpisode {
                            episode,
                            modules,
                            beta,
                        } => {
                            let done = self.episode(episode, modules, beta)?;
                            let played = done.played.clone();
                            self.tell_coordinator(&WorldToCoordinator::EpisodeDone(done))?;
                            self.tell_played(episode, &played)?;
                        }
                        CoordinatorToWorld::Shutdown => {
                            self.summarize_refusals(None);
                            self.log_round_stats();
                            if self.refused > 0 {
                                tracing::warn!(
                                    refused = self.refused,
                                    "requests refused over the run"
                                );
                            }
                            return Ok(());
                        }
                        other => self.control(other)?,
                    }
                }
                Incoming::Hot(f) => {
                    refuse!(self, ?f, "request outside an episode; refused");
                }
            }
        }
    }

    /// Runs episode `episode` of `modules` modules at temperature `beta`.
    fn episode(
        &mut self,
        episode: u32,
        modules: u32,
        beta: f64,
    ) -> Result<EpisodeDone, WorldError> {
        let here = self.core.modules();
        if modules != here {
            return Err(WorldError::WrongSize {
                episode,
                asked: modules,
                here,
            });
        }
        self.summarize_refusals(None);
        let before = self.rounds.stats;
        match self.cfg.execution {
            Execution::Sync => self.run_sync(episode, beta)?,
            Execution::Async => self.run_async(episode, beta)?,
        }
        if self.cfg.learning == shared::config::Learning::Agreement {
            self.tell_contacts(episode)?;
        }
        self.summarize_refusals(Some(episode));
        self.episode_done(episode, before)
    }

    /// The report of episode `episode` (`before`: the rounds' costs before it began);
    /// fails if the robot did not stay whole (one face-connected robot, no module lost).
    fn episode_done(
        &mut self,
        episode: u32,
        before: rounds::RoundStats,
    ) -> Result<EpisodeDone, WorldError> {
        if !self.core.is_whole() {
            return Err(WorldError::Broken(episode));
        }
        let tally = self.core.tally();
        Ok(EpisodeDone {
            episode,
            modules: self.core.lattice().module_count() as u32,
            sum_x_start: self.core.start_sum_x(),
            sum_x_end: self.core.lattice().sum_x(),
            moves: tally.moves,
            failed: tally.failed,
            requests: tally.requests,
            refused: self.refused,
            turn_frames: self.rounds.stats.frames - before.frames,
            rechecks: self.rounds.stats.rechecks - before.rechecks,
            played: self.take_played_list(),
        })
    }

    /// Publishes the lattice after round `step` of episode `episode` to whoever watches.
    fn publish(&mut self, episode: u32, step: u32) {
        // Nobody watches (most runs): no snapshot to build and encode every round.
        if !self.t.has_watchers() {
            return;
        }
        let xy = |v: &[crate::Pos]| v.iter().map(|p| (p.x, p.y)).collect();
        let frame = StateFrame {
            episode,
            step,
            modules: xy(self.core.lattice().positions()),
            obstacles: xy(self.core.lattice().obstacles()),
            start_sum_x: self.core.initial().sum_x(),
        };
        if let Ok(bytes) = bincode::serde::encode_to_vec(&frame, bincode::config::standard()) {
            if let Err(e) = self.t.publish_state(&bytes) {
                tracing::debug!(error = %e, "state not published");
            }
        }
    }

    /// Sends `msg` (of episode `episode`) to module `id`'s agent; `false` if its endpoint
    /// is gone (the agent ended, or its link dropped). The module is inert from then on,
    /// the coordinator hears of it (`AgentGone`, before the episode's `EpisodeDone`, so
    /// its accounting knows why fewer requests came), and the world goes on.
    fn send_to_agent(
        &mut self,
        id: u32,
        episode: u32,
        msg: &WorldToAgent,
    ) -> Result<bool, WorldError> {
        let frame = msg.encode();
        self.deliver(id, episode, |t| t.send_hot(Peer::Agent(id), &frame))
    }

    /// `send` to module `id`'s agent, as [`Self::send_to_agent`] sends.
    fn deliver(
        &mut self,
        id: u32,
        episode: u32,
        send: impl FnOnce(&mut T) -> Result<(), TransportError>,
    ) -> Result<bool, WorldError> {
        match send(&mut self.t) {
            Ok(()) => Ok(true),
            Err(e) if e.is_absent_peer() => {
                tracing::warn!(module = id, error = %e, "agent gone; its module is inert");
                self.core.set_inert(id, true);
                // A coordinator that is gone too has nothing to hear: the run ends anyway.
                if let Err(e) = self.tell_coordinator(&WorldToCoordinator::AgentGone {
                    module: id,
                    episode,
                }) {
                    tracing::debug!(error = %e, "AgentGone not delivered");
                }
                Ok(false)
            }
            Err(e) => Err(e.into()),
        }
    }

    fn tell_coordinator(&mut self, msg: &WorldToCoordinator) -> Result<(), TransportError> {
        self.t.send_ctrl(
            Peer::Coordinator,
            &encode(Direction::WorldToCoordinator, msg),
        )
    }
}
