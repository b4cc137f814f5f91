//! `coordinator swarm`: the distributed system. One world-server, one agent per module,
//! this coordinator driving the episodes over a transport. [`run_swarm`] runs the real
//! binaries as child processes over iceoryx2; [`run_swarm_on`] takes any transport and
//! any way of running nodes (the protocol tests: threads on the in-memory transport).
//!
//! The driver ([`Driver`]) is split by what it holds:
//!
//! | file | what |
//! |---|---|
//! | `driver.rs` | the `Driver`: who is in the run, sending to the world and the agents |
//! | `inbox.rs` | receiving: messages checked for their sender, node events, heartbeats |
//! | `register.rs` | start-up: processes say hello, agents (re)started |
//! | `collect.rs` | waiting for one answer from each living agent |
//! | `episode.rs` | one episode: the world runs it, the agents learn from its reward |
//! | `failures.rs` | a dead or silent agent: inert, restart (budget, backoff) or abort |
//! | `world_restart.rs` | a dead world-server: the run's processes started again from the last checkpoint |
//! | `state.rs` | checkpoints, resuming, IGAPS stages, saving the policies |
//! | `traffic.rs` | the learning messages of each episode (`messages.csv`) |
//! | `run.rs` | the run: start-up, then the common run loop (`learning::run_loop`) |
//! | `nodes.rs` | who runs the nodes: local processes (`supervisor.rs`), threads, ... |
//! | `network.rs` | the transport options (`--transport`, `--listen`, `--remote-modules`, ...) |
//! | `zenoh.rs` | the run over Zenoh (`--transport zenoh`, feature `zenoh`), remote modules that join |
//! | `placement.rs` | on which cores the processes run (`--placement`) |

mod collect;
mod driver;
mod episode;
mod failures;
mod heartbeats;
mod inbox;
pub mod limits;
pub mod network;
pub mod nodes;
pub mod orphans;
pub mod placement;
mod register;
mod run;
mod state;
pub mod supervisor;
pub mod traffic;
mod world_restart;
#[cfg(feature = "zenoh")]
pub mod zenoh;

pub use driver::Driver;
pub use nodes::{Launch, NodeEvent, NodeState, Nodes, ProcessNodes};
pub use run::run_swarm_on;

/// Runs `cfg` as a swarm of processes (the `world-server` and `agent` binaries beside
/// this coordinator): over iceoryx2 on this host, or over Zenoh with `--transport zenoh`
/// (`opts.network`); writes the same files as `coordinator train`, and `logs/`.
pub fn run_swarm(
    cfg: &shared::config::RunConfig,
    dir: &learning::output::RunDir,
    opts: &SwarmOptions,
) -> anyhow::Result<learning::run_loop::Summary> {
    match &opts.network {
        #[cfg(feature = "zenoh")]
        Some(n) => zenoh::run_swarm_zenoh(cfg, dir, opts, n),
        #[cfg(not(feature = "zenoh"))]
        Some(_) => anyhow::bail!("--transport zenoh: {}", shared::transport::NO_ZENOH),
        None => run::run_swarm_ipc(cfg, dir, opts),
    }
}

use learning::run_loop::CheckpointOptions;
use std::time::Duration;

/// What to do when an agent process dies or falls silent.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum OnAgentFailure {
    /// Its module stays in the lattice as a passive block (keeps its cell, counts in the
    /// reward, never moves) for the rest of the run.
    Inert,
    /// A new agent process takes the module over after the episode, from the last
    /// checkpoint (pooled: the live pooled policy), within a restart budget, with backoff.
    Restart,
    /// Stop the run cleanly.
    Abort,
}

/// Options of a swarm run beyond its configuration.
#[derive(Clone, Debug)]
pub struct SwarmOptions {
    /// The run's transport namespace (default: a fresh unique id).
    pub run_id: Option<String>,
    /// How long to wait for every process to register.
    pub start_timeout: Duration,
    /// How long a step of the protocol may take before the run is declared stuck.
    pub step_timeout: Duration,
    /// Checkpoints and resuming.
    pub checkpoints: CheckpointOptions,
    /// What a dead or silent agent leads to.
    pub on_agent_failure: OnAgentFailure,
    /// How many times each module's agent may be restarted.
    pub restart_budget: u32,
    /// How many times the world-server may die and be restarted over the run (every
    /// process of the run started again from the last checkpoint; 0: the run stops).
    pub world_restarts: u32,
    /// An agent that owes a message and stays silent this long is taken for dead (killed).
    pub agent_timeout: Duration,
    /// Test-only fault injection: (module, fault spec) for the first process of that
    /// module, which runs the tests' faulty peer (`fault-agent`) instead of `agent`.
    pub misbehave: Vec<(u32, String)>,
    /// The run over Zenoh (`--transport zenoh`); `None`: iceoryx2.
    pub network: Option<network::Network>,
    /// Where the processes run (`None`: the default of the run's mode, see
    /// [`placement`]).
    pub placement: Option<placement::Placement>,
    /// How far ahead the world-server plans synchronous rounds (the curve is the same
    /// either way).
    pub rounds: world::server::RoundProtocol,
}

impl SwarmOptions {
    /// The options of a run of `agents` agents: the agent timeout (`--agent-timeout-ms`:
    /// heartbeats, the world's turns) and the step timeout hold for up to
    /// [`TIMEOUT_AGENTS`] agents, and grow in proportion beyond (twice at 200, ten times
    /// at 1,000). On one core a round of heartbeats, an episode's control messages and a
    /// start-up all take time in proportion to N, and an agent that is alive but waits for
    /// the core behind a thousand others is not hung (issue 23: 32 of 300 healthy agents
    /// were killed for silence beside a `cargo build`).
    pub fn for_agents(&self, agents: u32) -> SwarmOptions {
        let k = agents.div_ceil(TIMEOUT_AGENTS).max(1);
        SwarmOptions {
            agent_timeout: self.agent_timeout * k,
            step_timeout: self.step_timeout * k,
            ..self.clone()
        }
    }
}

/// Up to this many agents the timeouts are as given; beyond, they grow with N
/// ([`SwarmOptions::for_agents`]).
pub const TIMEOUT_AGENTS: u32 = 100;

impl Default for SwarmOptions {
    fn default() -> Self {
        SwarmOptions {
            run_id: None,
            start_timeout: Duration::from_secs(60),
            step_timeout: Duration::from_secs(30),
            checkpoints: CheckpointOptions::default(),
            on_agent_failure: OnAgentFailure::Restart,
            restart_budget: 3,
            world_restarts: 3,
            agent_timeout: Duration::from_secs(2),
            misbehave: Vec::new(),
            network: None,
            placement: None,
            rounds: Default::default(),
        }
    }
}
