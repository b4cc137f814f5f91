//! `coordinator swarm --transport zenoh`: the run over Zenoh (crate `transport-zenoh`, in a
//! build with the `zenoh` feature; its options are [`super::network`]).
//! The coordinator's endpoint listens (`--listen`, the loopback unless asked); the
//! processes it starts connect to it; remote modules (`--remote-modules`) are agents
//! that join from other hosts with the printed command ([`RemoteNodes`]).

use super::network::Network;
use super::nodes::{Launch, NodeEvent, NodeState, Nodes, ProcessNodes};
use super::run::run_swarm_on;
use super::SwarmOptions;
use anyhow::{bail, Context, Result};
use learning::output::RunDir;
use learning::run_loop::Summary;
use shared::config::RunConfig;
use shared::rng::{self, Stream};
use shared::transport::{Peer, Routes, SwarmLayout, TransportArgs, TransportKind};
use std::collections::{BTreeSet, HashMap, VecDeque};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// A joined agent whose endpoint is not seen alive this long after its join failed.
const COME_UP: Duration = Duration::from_secs(10);
use transport_zenoh::join::{self, Admit, JoinOffer, JoinRequest, JoinService};
use transport_zenoh::{epoch_now, LiveHandle, PeerState, ZenohOptions};
use transport_zenoh::{net, ZenohTransport};

/// Runs `cfg` as a swarm over Zenoh: the world-server and the local agents as child
/// processes, the remote modules' agents as they join.
pub fn run_swarm_zenoh(
    cfg: &RunConfig,
    dir: &RunDir,
    opts: &SwarmOptions,
    n: &Network,
) -> Result<Summary> {
    if opts.placement.is_some() {
        bail!("--placement places the processes of an iceoryx2 run; a Zenoh run's are placed by the system");
    }
    let agents = world::format::initial_lattice(&cfg.robot)?.module_count() as u32;
    if let Some(&m) = n.remote.iter().find(|&&m| m >= agents) {
        bail!("--remote-modules {m}: the robot has modules 0..{agents}");
    }
    if !n.remote.is_empty() && cfg.algorithm == shared::config::Algorithm::Igaps {
        bail!("--remote-modules: IGAPS stages restart every agent; run remote modules with gaps or llgaps");
    }
    let config_path = std::path::absolute(dir.path("run.toml")).context("resolving run.toml")?;
    let run_id = opts
        .run_id
        .clone()
        .unwrap_or_else(|| shared::transport::unique_run_id("swarm"));
    let layout: SwarmLayout = shared::messages::layout_for(&run_id, agents, cfg);
    let o = ZenohOptions {
        listen: vec![n.listen.clone()],
        config_file: n.zenoh_config.clone(),
        ..ZenohOptions::default()
    };
    let t = ZenohTransport::open(&layout, Peer::Coordinator, &o)
        .context("opening the coordinator's Zenoh endpoint")?;
    let locators = t.locators();
    let loopback = locators
        .iter()
        .find(|l| net::is_loopback(l).unwrap_or(false))
        .or(locators.first())
        .cloned()
        .context("the coordinator's Zenoh session listens nowhere")?;
    // What remote agents connect to: the address asked for, its port the one given.
    let public = if net::is_loopback(&n.listen).unwrap_or(true) {
        loopback.clone()
    } else {
        locators
            .iter()
            .find(|l| !net::is_loopback(l).unwrap_or(true))
            .cloned()
            .unwrap_or_else(|| loopback.clone())
    };
    eprintln!("swarm run id {run_id} over zenoh; the coordinator listens on {locators:?}");
    let net_args = TransportArgs {
        transport: TransportKind::Zenoh,
        connect: Some(loopback),
        zenoh_config: n.zenoh_config.clone(),
    };
    let common = [
        vec![
            "--run-id".to_string(),
            run_id.clone(),
            "--agents".into(),
            agents.to_string(),
            "--config".into(),
            config_path.display().to_string(),
        ],
        net_args.to_args(),
    ]
    .concat();
    let world = vec![
        "--turn-timeout-ms".into(),
        opts.for_agents(agents)
            .agent_timeout
            .as_millis()
            .to_string(),
        "--rounds".into(),
        opts.rounds.to_string(),
    ];
    let launch = Launch {
        faults: opts.misbehave.clone(),
        ..Launch::here(&dir.path("logs"), common, world)?
    };
    let local = ProcessNodes::new(launch)?;
    if n.remote.is_empty() {
        return run_swarm_on(cfg, dir, opts, t, local);
    }
    let token = join::new_token().context("drawing the join token")?;
    let remote = RemoteNodes::new(local, &t, n, &public, &token);
    let admit = remote.admit(cfg, &layout, public.clone());
    let _service = JoinService::serve(t.session(), &run_id, &token, admit)
        .context("opening the join service")?;
    let mut opts = opts.clone();
    // Remote agents take as long as a person starting them.
    opts.start_timeout = opts.start_timeout.max(n.join_timeout);
    run_swarm_on(cfg, dir, &opts, t, remote)
}

/// A remote module's agent, as the coordinator sees it.
#[derive(Clone, Debug, Default)]
struct Remote {
    /// The epoch of the endpoint the next (or current) agent of the module gets;
    /// `None` while the module waits for no agent.
    epoch: Option<u64>,
    /// The current agent joined (from this host, at this time).
    joined: Option<(String, Instant)>,
    /// Its end was reported to the driver.
    reported: bool,
}

/// The run's nodes: the local processes (`local`), and the remote modules' agents, which
/// join over the network. A remote agent whose link drops (its liveliness token gone)
/// is an agent that exited; "starting" one prints the command and lets the join service
/// admit the module's next agent.
pub struct RemoteNodes<N> {
    local: N,
    live: LiveHandle,
    remote: BTreeSet<u32>,
    state: Arc<Mutex<HashMap<u32, Remote>>>,
    events: VecDeque<NodeEvent>,
    endpoint: String,
    token: String,
    run_id: String,
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

impl<N: Nodes> RemoteNodes<N> {
    fn new(local: N, t: &ZenohTransport, n: &Network, endpoint: &str, token: &str) -> Self {
        RemoteNodes {
            local,
            live: t.live_handle(),
            remote: n.remote.iter().copied().collect(),
            state: Arc::default(),
            events: VecDeque::new(),
            endpoint: endpoint.to_string(),
            token: token.to_string(),
            run_id: t.run_id().to_string(),
        }
    }

    /// What the join service lets in: the next agent of a remote module that waits for
    /// one, with the run's configuration, its endpoint's epoch, the initial policy and
    /// the module's initial stream (a restarted module's state comes after it joined,
    /// as for any restarted agent).
    fn admit(&self, cfg: &RunConfig, layout: &SwarmLayout, endpoint: String) -> Arc<Admit> {
        let state = self.state.clone();
        let cfg = cfg.clone();
        let agents = layout.agents;
        let mesh = layout.routes == Routes::Mesh;
        let run_id = layout.run_id.clone();
        let policy = agent::init::initial_policy(&cfg).map(|p| {
            p.to_file(cfg.beta.at(0, cfg.episodes), "initial")
                .to_bytes()
        });
        Arc::new(move |r: &JoinRequest| {
            let mut s = lock(&state);
            let Some(m) = s.get_mut(&r.module) else {
                return Err(format!(
                    "module {} is not a remote module of this run",
                    r.module
                ));
            };
            let Some(epoch) = m.epoch else {
                return Err(format!("module {} waits for no agent now", r.module));
            };
            if let Some((host, _)) = &m.joined {
                return Err(format!(
                    "module {} has an agent already (from {host})",
                    r.module
                ));
            }
            let policy = policy.as_ref().map_err(|e| e.to_string())?.clone();
            m.joined = Some((r.host.clone(), Instant::now()));
            eprintln!("coordinator: module {} joined from {}", r.module, r.host);
            Ok(JoinOffer {
                run_id: run_id.clone(),
                agents,
                mesh,
                config: cfg.to_toml(),
                epoch,
                policy,
                rng: rng::save_state(&rng::stream(cfg.seed, Stream::Module(r.module))),
                connect: vec![endpoint.clone()],
                lease_ms: ZenohOptions::default().lease.as_millis() as u64,
            })
        })
    }

    /// The command that starts module `i`'s agent on another host.
    pub fn join_command(&self, i: u32) -> String {
        format!(
            "agent --join {} --token {} --module {i}",
            self.endpoint, self.token
        )
    }
}

impl<N: Nodes> Nodes for RemoteNodes<N> {
    fn start(&mut self, who: Peer, label: &str) -> Result<u64> {
        let Peer::Agent(i) = who else {
            return self.local.start(who, label);
        };
        if !self.remote.contains(&i) {
            return self.local.start(who, label);
        }
        let epoch = epoch_now();
        lock(&self.state).insert(
            i,
            Remote {
                epoch: Some(epoch),
                ..Remote::default()
            },
        );
        println!(
            "module {i} is remote (run {}): start its agent on its host with\n  {}",
            self.run_id,
            self.join_command(i)
        );
        Ok(epoch)
    }

    fn next_event(&mut self) -> Option<NodeEvent> {
        if let Some(e) = self.local.next_event() {
            return Some(e);
        }
        let mut s = lock(&self.state);
        for (&i, m) in s.iter_mut() {
            let Some(epoch) = m.epoch else { continue };
            let Some((_, at)) = m.joined.as_ref().filter(|_| !m.reported) else {
                continue;
            };
            let why = match self.live.state(Peer::Agent(i)) {
                PeerState::Gone(e) if e >= epoch => "the link to it dropped",
                PeerState::Alive(e) if e >= epoch => continue,
                _ if at.elapsed() > COME_UP => "it joined but its endpoint never came up",
                _ => continue,
            };
            m.reported = true;
            self.events.push_back(NodeEvent::Exited {
                who: Peer::Agent(i),
                instance: epoch,
                status: format!("remote agent of module {i}: {why}"),
            });
        }
        drop(s);
        self.events.pop_front()
    }

    fn instance(&self, who: Peer) -> Option<u64> {
        match who {
            Peer::Agent(i) if self.remote.contains(&i) => lock(&self.state).get(&i)?.epoch,
            _ => self.local.instance(who),
        }
    }

    fn pid(&self, who: Peer) -> Option<u32> {
        match who {
            Peer::Agent(i) if self.remote.contains(&i) => None,
            _ => self.local.pid(who),
        }
    }

    fn kill(&mut self, who: Peer) {
        match who {
            Peer::Agent(i) if self.remote.contains(&i) => {
                // A process on another host cannot be killed from here: it is out of the
                // run (its module's next agent has a newer epoch; its messages are
                // refused once that one joins).
                tracing::warn!(
                    module = i,
                    "a remote agent cannot be killed; taken for failed"
                );
                let mut s = lock(&self.state);
                if let Some(m) = s.get_mut(&i).filter(|m| !m.reported) {
                    m.reported = true;
                    self.events.push_back(NodeEvent::Exited {
                        who,
                        instance: m.epoch.unwrap_or(0),
                        status: format!("the remote agent of module {i} was given up"),
                    });
                }
            }
            _ => self.local.kill(who),
        }
    }

    fn describe(&self, who: Peer) -> NodeState {
        match who {
            Peer::Agent(i) if self.remote.contains(&i) => {
                let s = lock(&self.state);
                let text = match s.get(&i).and_then(|m| m.joined.clone()) {
                    Some((host, _)) => format!("remote agent of module {i}, joined from {host}"),
                    None => format!("remote module {i}: waiting for its agent to join"),
                };
                NodeState {
                    text,
                    waiting: false,
                }
            }
            _ => self.local.describe(who),
        }
    }

    fn last_words(&self, who: Peer) -> Option<String> {
        self.local.last_words(who)
    }

    fn finish(self, grace: Duration) {
        self.local.finish(grace)
    }
}
