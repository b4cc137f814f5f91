//! A swarm in one test process: the world-server and the agents as threads on the
//! in-memory transport, run by the real driver through its [`Nodes`] interface. The
//! protocol is the one the processes speak, bit for bit; only the transport and the way
//! nodes start and die differ (a thread "dies" by ending its loop, and is "killed" by a
//! flag its transport obeys).

use crate::fault::{Fault, FaultyTransport, Host};
use agent::node::{Agent, AgentOptions};
use coordinator::swarm::{NodeEvent, NodeState, Nodes, SwarmOptions};
use learning::output::RunDir;
use learning::run_loop::Summary;
use shared::config::RunConfig;
use shared::transport::{MemoryHub, Peer, Transport};
use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{channel, Receiver, Sender};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};
use world::server::{World, WorldOptions};

struct Running {
    instance: u64,
    killed: Arc<AtomicBool>,
    handle: JoinHandle<()>,
}

/// The nodes of a run as threads on a [`MemoryHub`].
pub struct ThreadNodes {
    hub: MemoryHub,
    cfg: RunConfig,
    world_opts: WorldOptions,
    agent_opts: AgentOptions,
    faults: Vec<(u32, Fault)>,
    /// Modules whose first agent was started (a fault is for that one only).
    started: Vec<u32>,
    running: HashMap<Peer, Running>,
    next_instance: u64,
    tx: Sender<NodeEvent>,
    rx: Receiver<NodeEvent>,
    /// Set by a test to stop the run as a Ctrl-C would.
    pub interrupt: Arc<AtomicBool>,
    interrupt_told: bool,
}

impl ThreadNodes {
    /// The nodes of run `cfg` on `hub`, the world's turn timeout `turn_timeout`, module
    /// `m`'s first agent misbehaving as `faults` says.
    pub fn new(
        hub: &MemoryHub,
        cfg: &RunConfig,
        turn_timeout: Duration,
        faults: &[(u32, Fault)],
    ) -> ThreadNodes {
        let (tx, rx) = channel();
        ThreadNodes {
            hub: hub.clone(),
            cfg: cfg.clone(),
            world_opts: WorldOptions {
                turn_timeout,
                ..WorldOptions::default()
            },
            agent_opts: AgentOptions::default(),
            faults: faults.to_vec(),
            started: Vec::new(),
            running: HashMap::new(),
            next_instance: 1,
            tx,
            rx,
            interrupt: Arc::new(AtomicBool::new(false)),
            interrupt_told: false,
        }
    }

    fn spawn_thread(
        &mut self,
        who: Peer,
        body: impl FnOnce() -> String + Send + 'static,
        killed: Arc<AtomicBool>,
    ) -> u64 {
        let instance = self.next_instance;
        self.next_instance += 1;
        let tx = self.tx.clone();
        let handle = std::thread::Builder::new()
            .name(who.to_string())
            .spawn(move || {
                let status = body();
                let _ = tx.send(NodeEvent::Exited {
                    who,
                    instance,
                    status,
                });
            })
            .expect("a thread for a node");
        self.running.insert(
            who,
            Running {
                instance,
                killed,
                handle,
            },
        );
        instance
    }
}

/// How a node's loop ended, as its exit status.
fn status<E: std::fmt::Display>(r: Result<(), E>) -> String {
    match r {
        Ok(()) => "ended".into(),
        Err(e) => format!("ended with an error: {e}"),
    }
}

impl Nodes for ThreadNodes {
    fn start(&mut self, who: Peer, _label: &str) -> anyhow::Result<u64> {
        let killed = Arc::new(AtomicBool::new(false));
        let cfg = self.cfg.clone();
        match who {
            Peer::Agent(i) => {
                let mut fault = Fault::None;
                if !self.started.contains(&i) {
                    self.started.push(i);
                    if let Some((_, f)) = self.faults.iter().find(|(m, _)| *m == i) {
                        fault = *f;
                    }
                }
                let t = self.hub.endpoint(who)?;
                // Every agent's transport obeys the kill flag (a killed agent's endpoint
                // goes as a killed process's would); only a faulty one misbehaves.
                let t = FaultyTransport::new(
                    t,
                    fault,
                    self.hub.layout().agents,
                    Host::Thread {
                        killed: killed.clone(),
                    },
                );
                let policy = agent::init::initial_policy(&cfg)?;
                let opts = self.agent_opts;
                let dying = killed.clone();
                Ok(self.spawn_thread(
                    who,
                    move || {
                        // The loop's end drops the endpoint.
                        let ended = status(Agent::new(t, cfg, i, policy, opts).run());
                        if matches!(fault, Fault::VanishAt(_)) {
                            // Its endpoint is gone; its node's end is news only once the
                            // coordinator gives it up.
                            while !dying.load(Ordering::SeqCst) {
                                std::thread::sleep(Duration::from_millis(2));
                            }
                        }
                        ended
                    },
                    killed,
                ))
            }
            _ => {
                let t = self.hub.endpoint(who)?;
                let world = World::new(t, cfg, self.world_opts)?;
                Ok(self.spawn_thread(who, move || status(world.serve()), killed))
            }
        }
    }

    fn next_event(&mut self) -> Option<NodeEvent> {
        if !self.interrupt_told && self.interrupt.load(Ordering::SeqCst) {
            self.interrupt_told = true;
            return Some(NodeEvent::Interrupted);
        }
        self.rx.try_recv().ok()
    }

    fn instance(&self, who: Peer) -> Option<u64> {
        self.running.get(&who).map(|r| r.instance)
    }

    fn pid(&self, _who: Peer) -> Option<u32> {
        None
    }

    fn kill(&mut self, who: Peer) {
        if let Some(r) = self.running.get(&who) {
            r.killed.store(true, Ordering::SeqCst);
        }
    }

    fn describe(&self, who: Peer) -> NodeState {
        let text = match self.running.get(&who) {
            Some(r) if r.handle.is_finished() => "thread ended".to_string(),
            Some(_) => "thread running".to_string(),
            None => "not started".to_string(),
        };
        NodeState {
            text,
            waiting: false,
        }
    }

    fn finish(mut self, grace: Duration) {
        let deadline = Instant::now() + grace;
        while self.running.values().any(|r| !r.handle.is_finished()) && Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(2));
        }
        for r in self.running.values() {
            r.killed.store(true, Ordering::SeqCst);
        }
        for (_, r) in self.running.drain() {
            let _ = r.handle.join();
        }
    }
}

/// Runs `cfg` as a swarm of threads on the in-memory transport (run id `run_id`) with
/// the real driver, writing into `dir` as `coordinator swarm` would (without `logs/`);
/// module `m`'s first agent misbehaves as `faults` says.
pub fn swarm_in_threads(
    cfg: &RunConfig,
    dir: &std::path::Path,
    opts: &SwarmOptions,
    faults: &[(u32, Fault)],
) -> anyhow::Result<Summary> {
    let (summary, _) = swarm_in_threads_with(cfg, dir, opts, faults, |_| {})?;
    Ok(summary)
}

/// As [`swarm_in_threads`]; `tweak` may set the nodes up further (e.g. keep the interrupt
/// flag to stop the run as Ctrl-C would). Returns the run's summary and its hub.
pub fn swarm_in_threads_with(
    cfg: &RunConfig,
    dir: &std::path::Path,
    opts: &SwarmOptions,
    faults: &[(u32, Fault)],
    tweak: impl FnOnce(&mut ThreadNodes),
) -> anyhow::Result<(Summary, MemoryHub)> {
    let agents = world::format::initial_lattice(&cfg.robot)?.module_count() as u32;
    let run_id = opts
        .run_id
        .clone()
        .unwrap_or_else(|| crate::unique("threads"));
    let layout = shared::messages::layout_for(&run_id, agents, cfg);
    let hub = MemoryHub::new(&layout)?;
    let t = hub.endpoint(Peer::Coordinator)?;
    let mut nodes = ThreadNodes::new(&hub, cfg, opts.agent_timeout, faults);
    nodes.world_opts.rounds = opts.rounds;
    tweak(&mut nodes);
    let rd = RunDir::create(dir)?;
    let summary = coordinator::swarm::run_swarm_on(cfg, &rd, opts, t, nodes)?;
    Ok((summary, hub))
}

/// Whether an endpoint of `hub`'s run is still open (a node left behind).
pub fn any_endpoint_open(hub: &MemoryHub) -> bool {
    let Ok(probe) = hub.endpoint(Peer::Coordinator) else {
        return true;
    };
    hub.layout()
        .peers()
        .filter(|p| *p != Peer::Coordinator)
        .any(|p| probe.peer_alive(p).unwrap_or(true))
}
