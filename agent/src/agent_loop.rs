//! The agent process's loop: answer turns with actions, learn at each episode's end.

use crate::{Learner, SparseCounts};
use anyhow::{bail, Context, Result};
use shared::config::RunConfig;
use shared::messages::agent_to_coordinator::AgentToCoordinator;
use shared::messages::agent_to_world::AgentToWorld;
use shared::messages::coordinator_to_agent::{CoordinatorToAgent, WireCounts};
use shared::messages::world_to_agent::WorldToAgent;
use shared::messages::{decode, encode, Direction};
use shared::rng::{self, Stream};
use shared::transport::{Incoming, IpcOptions, IpcTransport, Peer, Transport};
use std::path::PathBuf;
use std::time::{Duration, Instant};

#[derive(clap::Parser, Debug, Clone)]
#[command(name = "agent", version, about = "One learning module of the swarm (started by the coordinator)")]
pub struct AgentArgs {
    /// The run's id: its iceoryx2 namespace.
    #[arg(long)]
    pub run_id: String,
    /// This agent's module id.
    #[arg(long)]
    pub module: u32,
    /// Number of agents in the swarm.
    #[arg(long)]
    pub agents: u32,
    /// The run's configuration (run.toml).
    #[arg(long)]
    pub config: PathBuf,
    /// Start from this policy file instead of the configuration's initial policy.
    #[arg(long)]
    pub policy: Option<PathBuf>,
    /// Exit when the coordinator or world-server has been gone this long (ms).
    #[arg(long, default_value_t = 2000)]
    pub orphan_timeout_ms: u64,
}

pub fn to_wire(c: &SparseCounts) -> WireCounts {
    WireCounts {
        actions: c.actions,
        obs: c.obs.clone(),
        counts: c.counts.clone(),
    }
}

pub fn from_wire(c: WireCounts) -> SparseCounts {
    SparseCounts {
        actions: c.actions,
        obs: c.obs,
        counts: c.counts,
    }
}

/// A cheap fingerprint of parameters (FNV-1a over their bits), to check that pooled
/// learners stay identical.
pub fn checksum(params: &[f64]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for p in params {
        for b in p.to_bits().to_le_bytes() {
            h ^= u64::from(b);
            h = h.wrapping_mul(0x0000_0100_0000_01b3);
        }
    }
    h
}

pub fn run_agent(args: &AgentArgs) -> Result<()> {
    let cfg = RunConfig::load(&args.config).with_context(|| format!("loading {}", args.config.display()))?;
    let me = args.module;
    if me >= args.agents {
        bail!("--module {me} is not below --agents {}", args.agents);
    }
    let policy = match &args.policy {
        Some(p) => {
            let f = shared::policy_file::PolicyFile::load(p)?;
            f.expect_shape(cfg.observation, shared::Action::COUNT as u16, &p.display().to_string())?;
            crate::AnyPolicy::from_file(&f, &p.display().to_string())?
        }
        None => crate::init::initial_policy(&cfg)?,
    };
    let observations = cfg.observation.count();
    let layout = shared::messages::layout_for(&args.run_id, args.agents, &cfg);
    let mut t = IpcTransport::open(&layout, Peer::Agent(me), &IpcOptions::default()).context("opening the agent's endpoint")?;
    if !t.wait_connected(Peer::Coordinator, Duration::from_secs(20))? {
        bail!("the coordinator of run {} is not there", args.run_id);
    }
    let hello = AgentToCoordinator::Hello { module: me, pid: std::process::id() };
    t.send_ctrl(Peer::Coordinator, &encode(Direction::AgentToCoordinator, &hello))?;

    let beta0 = cfg.beta.at(0, cfg.episodes);
    let mut learner = Learner::new(policy, cfg.alpha, beta0);
    let mut rng = rng::stream(cfg.seed, Stream::Module(me));
    let mut episode: Option<u32> = None;
    let mut last_heard = Instant::now();
    let orphan = Duration::from_millis(args.orphan_timeout_ms);
    let mut welcomed = false;
    loop {
        let Some(msg) = t.recv(Duration::from_millis(250))? else {
            // Orphan guard: if the coordinator or the world-server is gone, leave.
            if last_heard.elapsed() > orphan && !(t.peer_alive(Peer::Coordinator)? && t.peer_alive(Peer::World)?) {
                tracing::warn!(module = me, "coordinator or world-server gone; exiting");
                bail!("orphaned: the coordinator or the world-server went away");
            }
            continue;
        };
        last_heard = Instant::now();
        match msg {
            Incoming::Hot(f) => match WorldToAgent::decode(&f) {
                Ok(WorldToAgent::YourTurn { module, episode: e, step, observation, beta }) => {
                    if module != me || observation as usize >= observations {
                        tracing::warn!(module = me, ?f, "turn frame not for me or out of range; ignored");
                        continue;
                    }
                    if episode != Some(e) {
                        learner.begin_episode(beta);
                        episode = Some(e);
                    }
                    let a = learner.act(observation, &mut rng);
                    let reply = AgentToWorld::Act { module: me, episode: e, step, action: a as u8 };
                    t.send_hot(Peer::World, &reply.encode())?;
                }
                Ok(other) => tracing::warn!(module = me, ?other, "unexpected frame; ignored"),
                Err(e) => tracing::warn!(module = me, error = %e, "undecodable frame; ignored"),
            },
            Incoming::Ctrl(bytes) => {
                let m: CoordinatorToAgent = match decode(Direction::CoordinatorToAgent, &bytes) {
                    Ok(m) => m,
                    Err(e) => bail!("bad control message from the coordinator: {e}"),
                };
                match m {
                    CoordinatorToAgent::Welcome => welcomed = true,
                    CoordinatorToAgent::EpisodeEnd { episode: e, reward } => {
                        if cfg.learning == shared::config::Learning::Pooled {
                            let counts = to_wire(&learner.episode_counts());
                            let msg = AgentToCoordinator::Counts { module: me, episode: e, counts };
                            t.send_ctrl(Peer::Coordinator, &encode(Direction::AgentToCoordinator, &msg))?;
                        } else {
                            let own = learner.episode_counts();
                            if cfg.algorithm != shared::config::Algorithm::Handcoded {
                                learner.update(&own, reward);
                            }
                            send_updated(&mut t, me, e, &learner)?;
                        }
                    }
                    CoordinatorToAgent::PooledUpdate { episode: e, reward, counts } => {
                        let c = from_wire(counts);
                        if let Err(why) = c.validate(observations, shared::Action::COUNT) {
                            bail!("pooled counters of episode {e} refused: {why}");
                        }
                        if cfg.algorithm != shared::config::Algorithm::Handcoded {
                            learner.update(&c, reward);
                        }
                        send_updated(&mut t, me, e, &learner)?;
                    }
                    CoordinatorToAgent::SavePolicy { path, beta, note } => {
                        let file = learner.policy.to_file(beta, &note);
                        file.save(std::path::Path::new(&path))?;
                        let msg = AgentToCoordinator::Saved { module: me, path };
                        t.send_ctrl(Peer::Coordinator, &encode(Direction::AgentToCoordinator, &msg))?;
                    }
                    CoordinatorToAgent::Shutdown => {
                        tracing::debug!(module = me, welcomed, "shutdown");
                        return Ok(());
                    }
                }
            }
        }
    }
}

fn send_updated(t: &mut IpcTransport, me: u32, episode: u32, learner: &Learner) -> Result<()> {
    let msg = AgentToCoordinator::Updated { module: me, episode, checksum: checksum(learner.policy.as_dyn().params()) };
    t.send_ctrl(Peer::Coordinator, &encode(Direction::AgentToCoordinator, &msg))?;
    Ok(())
}
