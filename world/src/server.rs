//! The world-server's loop: owns the lattice, grants turns in the seeded random order of
//! each round (synchronous) or applies requests in arrival order (asynchronous), and
//! publishes the lattice after every round for observers.

use crate::Lattice;
use anyhow::{bail, Context, Result};
use shared::config::RunConfig;
use shared::messages::agent_to_world::AgentToWorld;
use shared::messages::coordinator_to_world::CoordinatorToWorld;
use shared::messages::world_to_agent::WorldToAgent;
use shared::messages::world_to_coordinator::WorldToCoordinator;
use shared::messages::{decode, encode, Direction};
use shared::rng::{self, Pcg64Mcg, Stream};
use shared::transport::{Incoming, IpcOptions, IpcTransport, Peer, StateBroadcast, Transport};
use shared::Action;
use std::path::PathBuf;
use std::time::{Duration, Instant};

#[derive(clap::Args, Debug, Clone)]
pub struct ServeArgs {
    /// The run's id: its iceoryx2 namespace.
    #[arg(long)]
    pub run_id: String,
    /// Number of agents in the swarm.
    #[arg(long)]
    pub agents: u32,
    /// The run's configuration (run.toml).
    #[arg(long)]
    pub config: PathBuf,
    /// Report an agent that has not answered its turn for this long (ms).
    #[arg(long, default_value_t = 5000)]
    pub turn_timeout_ms: u64,
}

/// A lattice snapshot as published to observers (bincode): episode, step, positions.
#[derive(serde::Serialize, serde::Deserialize, Debug, Clone, PartialEq)]
pub struct StateFrame {
    pub episode: u32,
    pub step: u32,
    pub modules: Vec<(i32, i32)>,
    pub obstacles: Vec<(i32, i32)>,
}

struct World {
    cfg: RunConfig,
    initial: Lattice,
    lattice: Lattice,
    rng: Pcg64Mcg,
    t: IpcTransport,
    order: Vec<u32>,
    turn_timeout: Duration,
    /// Requests the world refused (wrong id, wrong turn, bad action).
    refused: u64,
    /// Modules whose agent failed: passive blocks that get no turns.
    inert: Vec<bool>,
    /// Agents of the swarm (an IGAPS stage may use fewer).
    agents: u32,
}

pub fn serve(args: &ServeArgs) -> Result<()> {
    let cfg = RunConfig::load(&args.config)
        .with_context(|| format!("loading {}", args.config.display()))?;
    let initial = crate::format::initial_lattice(&cfg.robot)?;
    let n = initial.module_count() as u32;
    if n != args.agents {
        bail!(
            "the configuration's robot has {n} modules but --agents is {}",
            args.agents
        );
    }
    let layout = shared::messages::layout_for(&args.run_id, args.agents, &cfg);
    let mut t = IpcTransport::open(&layout, Peer::World, &IpcOptions::default())
        .context("opening the world's endpoint")?;
    if !t.wait_connected(Peer::Coordinator, Duration::from_secs(20))? {
        bail!("the coordinator of run {} is not there", args.run_id);
    }
    let hello = WorldToCoordinator::Hello {
        pid: std::process::id(),
        modules: n,
    };
    t.send_ctrl(
        Peer::Coordinator,
        &encode(Direction::WorldToCoordinator, &hello),
    )?;
    let mut w = World {
        rng: rng::stream(cfg.seed, Stream::World),
        lattice: initial.clone(),
        initial,
        t,
        order: (0..n).collect(),
        turn_timeout: Duration::from_millis(args.turn_timeout_ms),
        refused: 0,
        inert: vec![false; n as usize],
        agents: n,
        cfg,
    };
    let parent = std::os::unix::process::parent_id();
    let mut last_check = Instant::now();
    loop {
        let Some(msg) = w.t.recv(Duration::from_millis(500))? else {
            // Between episodes: is the coordinator (our parent) still there? The parent
            // id tells at the cost of one system call; the node listing (a directory
            // scan) only every 10 s, for a coordinator that is not our parent.
            if std::os::unix::process::parent_id() != parent {
                bail!("orphaned: the coordinator (parent process) went away");
            }
            if last_check.elapsed() < Duration::from_secs(10) {
                continue;
            }
            last_check = Instant::now();
            if !w.t.peer_alive(Peer::Coordinator)? {
                bail!("orphaned: the coordinator went away");
            }
            continue;
        };
        match msg {
            Incoming::Ctrl(bytes) => {
                match decode::<CoordinatorToWorld>(Direction::CoordinatorToWorld, &bytes) {
                    Ok(CoordinatorToWorld::Welcome) => {}
                    Ok(CoordinatorToWorld::RunEpisode {
                        episode,
                        modules,
                        beta,
                    }) => {
                        let here = w.initial.module_count() as u32;
                        if modules != here {
                            bail!(
                                "episode {episode} asks for {modules} modules, this world has {here}"
                            );
                        }
                        let done = match w.cfg.execution {
                            shared::config::Execution::Sync => w.run_sync(episode, beta)?,
                            shared::config::Execution::Async => w.run_async(episode, beta)?,
                        };
                        w.t.send_ctrl(
                            Peer::Coordinator,
                            &encode(Direction::WorldToCoordinator, &done),
                        )?;
                    }
                    Ok(CoordinatorToWorld::Shutdown) => return Ok(()),
                    Ok(other) => w.control(other)?,
                    Err(e) => bail!("bad control message from the coordinator: {e}"),
                }
            }
            Incoming::Hot(f) => {
                w.refused += 1;
                tracing::warn!(?f, "request outside an episode; refused");
            }
        }
    }
}

impl World {
    /// The invariant every episode must keep: one face-connected robot, no module lost.
    fn check_whole(&self, episode: u32) -> Result<()> {
        if self.lattice.module_count() != self.initial.module_count()
            || !self.lattice.is_connected()
        {
            bail!("episode {episode} ended with the robot broken apart: a bug in the rules");
        }
        Ok(())
    }

    fn publish(&mut self, episode: u32, step: u32) {
        let frame = StateFrame {
            episode,
            step,
            modules: self
                .lattice
                .positions()
                .iter()
                .map(|p| (p.x, p.y))
                .collect(),
            obstacles: self
                .lattice
                .obstacles()
                .iter()
                .map(|p| (p.x, p.y))
                .collect(),
        };
        if let Ok(bytes) = bincode::serde::encode_to_vec(&frame, bincode::config::standard()) {
            if let Err(e) = self.t.publish_state(&bytes) {
                tracing::debug!(error = %e, "state not published");
            }
        }
    }

    /// One synchronous episode: T rounds, each in a fresh random order, each module
    /// observing just before its own turn (exactly the engine's `run_sync`).
    fn run_sync(&mut self, episode: u32, beta: f64) -> Result<WorldToCoordinator> {
        self.lattice.clone_from(&self.initial);
        let start = self.lattice.sum_x();
        let n = self.lattice.module_count() as u32;
        let model = self.cfg.observation;
        let (mut moves, mut failed, mut requests) = (0u64, 0u64, 0u64);
        for step in 0..self.cfg.steps {
            for (i, o) in self.order.iter_mut().enumerate() {
                *o = i as u32;
            }
            rng::shuffle(&mut self.rng, &mut self.order);
            for k in 0..n as usize {
                let id = self.order[k];
                if self.inert[id as usize] {
                    continue;
                }
                let observation = self.lattice.observe(id, model);
                let turn = WorldToAgent::YourTurn {
                    module: id,
                    episode,
                    step,
                    observation,
                    beta,
                };
                self.t.send_hot(Peer::Agent(id), &turn.encode())?;
                let Some(action) = self.await_act_or_inert(id, episode, step)? else {
                    continue;
                };
                requests += 1;
                let action = self.cfg.actions.lattice_action(action as usize);
                if self.lattice.try_move(id, action) {
                    moves += 1;
                } else if action != Action::Nop {
                    failed += 1;
                }
            }
            self.publish(episode, step);
        }
        self.check_whole(episode)?;
        Ok(WorldToCoordinator::EpisodeDone {
            episode,
            modules: n,
            sum_x_start: start,
            sum_x_end: self.lattice.sum_x(),
            moves,
            failed,
            requests,
        })
    }

    /// One asynchronous episode: every agent acts on its own clock; each request is
    /// applied atomically, in arrival order, against the lattice as it is now, and answered
    /// exactly once. Ends when every module has taken T actions (or at the optional
    /// wall-clock limit, after which requests are answered as failed moves).
    fn run_async(&mut self, episode: u32, beta: f64) -> Result<WorldToCoordinator> {
        self.lattice.clone_from(&self.initial);
        let start = self.lattice.sum_x();
        let n = self.lattice.module_count() as u32;
        let steps = self.cfg.steps;
        let model = self.cfg.observation;
        let limit = self.cfg.async_clocks().episode_time_limit_ms;
        let began = Instant::now();
        for id in 0..n {
            self.t.send_hot(
                Peer::Agent(id),
                &WorldToAgent::Start {
                    module: id,
                    episode,
                    steps,
                    beta,
                }
                .encode(),
            )?;
        }
        let mut taken = vec![0u32; n as usize];
        let mut next_seq = vec![0u32; n as usize];
        let mut done = 0u32;
        let (mut moves, mut failed, mut requests) = (0u64, 0u64, 0u64);
        let mut last_progress = Instant::now();
        let mut published = 0u64;
        while done < n {
            let Some(msg) = self.t.recv(Duration::from_millis(200))? else {
                if last_progress.elapsed() > self.turn_timeout {
                    let silent: Vec<u32> = (0..n).filter(|&i| taken[i as usize] < steps).collect();
                    bail!("asynchronous episode {episode}: no request for {:?}; modules still owing actions: {silent:?}", self.turn_timeout);
                }
                continue;
            };
            let Incoming::Hot(f) = msg else {
                tracing::warn!("control message mid-episode ignored");
                continue;
            };
            let req = match AgentToWorld::decode(&f, self.cfg.actions.count()) {
                Ok(r) => r,
                Err(e) => {
                    self.refused += 1;
                    tracing::warn!(error = %e, "bad request refused");
                    continue;
                }
            };
            let id = req.module();
            if id >= n {
                self.refused += 1;
                tracing::warn!(id, "request for an unknown module refused");
                continue;
            }
            last_progress = Instant::now();
            let timed_out = limit > 0 && began.elapsed() > Duration::from_millis(limit);
            match req {
                AgentToWorld::Observe {
                    episode: e, seq, ..
                } if e == episode && seq == next_seq[id as usize] && taken[id as usize] < steps => {
                    let observation = self.lattice.observe(id, model);
                    let reply = WorldToAgent::Observation {
                        module: id,
                        episode,
                        seq,
                        observation,
                        beta,
                    };
                    self.t.send_hot(Peer::Agent(id), &reply.encode())?;
                }
                AgentToWorld::ActAsync {
                    episode: e,
                    seq,
                    action,
                    ..
                } if e == episode && seq == next_seq[id as usize] && taken[id as usize] < steps => {
                    requests += 1;
                    let action = self.cfg.actions.lattice_action(action as usize);
                    let moved = !timed_out && self.lattice.try_move(id, action);
                    if moved {
                        moves += 1;
                    } else if action != Action::Nop {
                        failed += 1;
                    }
                    taken[id as usize] += 1;
                    next_seq[id as usize] += 1;
                    if taken[id as usize] == steps {
                        done += 1;
                    }
                    self.t.send_hot(
                        Peer::Agent(id),
                        &WorldToAgent::ActResult {
                            module: id,
                            episode,
                            seq,
                            moved,
                        }
                        .encode(),
                    )?;
                    if requests / u64::from(n) > published {
                        published = requests / u64::from(n);
                        self.publish(episode, published as u32);
                    }
                }
                other => {
                    self.refused += 1;
                    tracing::warn!(?other, "out-of-order or duplicate request refused");
                }
            }
        }
        self.check_whole(episode)?;
        Ok(WorldToCoordinator::EpisodeDone {
            episode,
            modules: n,
            sum_x_start: start,
            sum_x_end: self.lattice.sum_x(),
            moves,
            failed,
            requests,
        })
    }

    /// Control messages between episodes beyond start and stop: checkpoints of the
    /// world's generator, and modules made inert or active.
    fn control(&mut self, m: CoordinatorToWorld) -> Result<()> {
        match m {
            CoordinatorToWorld::DumpRng => self.send_rng(),
            CoordinatorToWorld::RestoreRng { rng: state } => {
                self.rng = rng::load_state(&state)
                    .context("the coordinator sent a generator state that is not one")?;
                self.send_rng()
            }
            CoordinatorToWorld::Stage {
                stage,
                seed,
                modules,
                obstacles,
            } => {
                let answer = match self.set_stage(seed, &modules, &obstacles) {
                    Ok(()) => WorldToCoordinator::StageReady {
                        stage,
                        modules: modules.len() as u32,
                    },
                    Err(why) => WorldToCoordinator::Problem {
                        message: format!("stage {stage} refused: {why}"),
                    },
                };
                self.t.send_ctrl(
                    Peer::Coordinator,
                    &encode(Direction::WorldToCoordinator, &answer),
                )?;
                Ok(())
            }
            CoordinatorToWorld::SetInert { module, inert } => {
                match self.inert.get_mut(module as usize) {
                    Some(slot) => *slot = inert,
                    None => {
                        self.refused += 1;
                        tracing::warn!(module, "inert flag for an unknown module refused");
                    }
                }
                Ok(())
            }
            other => {
                tracing::warn!(?other, "unexpected control message ignored");
                Ok(())
            }
        }
    }

    /// IGAPS: takes stage robot `modules` on `obstacles` and re-seeds the generator;
    /// refuses a robot larger than the swarm, with two modules in a cell or a module on
    /// an obstacle, or not face-connected.
    fn set_stage(
        &mut self,
        seed: u64,
        modules: &[(i32, i32)],
        obstacles: &[(i32, i32)],
    ) -> std::result::Result<(), String> {
        let n = modules.len();
        if n == 0 || n > self.agents as usize {
            return Err(format!(
                "{n} modules, the swarm has 1..={} agents",
                self.agents
            ));
        }
        let pos = |v: &[(i32, i32)]| -> Vec<crate::Pos> {
            v.iter().map(|&(x, y)| crate::Pos::new(x, y)).collect()
        };
        let (m, o) = (pos(modules), pos(obstacles));
        let cells: std::collections::HashSet<crate::Pos> = m.iter().copied().collect();
        if cells.len() != n {
            return Err("two modules in one cell".into());
        }
        if o.iter().any(|p| cells.contains(p)) {
            return Err("a module on an obstacle".into());
        }
        let lattice = Lattice::new(m, o);
        if !lattice.is_connected() {
            return Err("the robot is not face-connected".into());
        }
        self.lattice = lattice.clone();
        self.initial = lattice;
        self.rng = rng::stream(seed, Stream::World);
        self.order = (0..n as u32).collect();
        self.inert = vec![false; n];
        Ok(())
    }

    fn send_rng(&mut self) -> Result<()> {
        let msg = WorldToCoordinator::Rng {
            rng: rng::save_state(&self.rng),
        };
        self.t.send_ctrl(
            Peer::Coordinator,
            &encode(Direction::WorldToCoordinator, &msg),
        )?;
        Ok(())
    }

    /// Module `id`'s action, or `None` if it became inert while the world waited (its
    /// agent failed: the coordinator said so, or it stayed silent past the turn timeout
    /// while the coordinator is there to hear about it).
    fn await_act_or_inert(&mut self, id: u32, episode: u32, step: u32) -> Result<Option<u8>> {
        match self.await_act(id, episode, step) {
            Ok(a) => Ok(Some(a)),
            Err(e) if e.downcast_ref::<InertNow>().is_some() => Ok(None),
            Err(e) => Err(e),
        }
    }

    /// Waits for module `id`'s action for (episode, step); refuses and counts any other
    /// request (another id speaking out of turn, a stale step, a bad action).
    fn await_act(&mut self, id: u32, episode: u32, step: u32) -> Result<u8> {
        let started = Instant::now();
        loop {
            let Some(msg) = self.t.recv(Duration::from_millis(200))? else {
                if started.elapsed() > self.turn_timeout {
                    let alive = self.t.peer_alive(Peer::Agent(id))?;
                    if self.t.peer_alive(Peer::Coordinator)? {
                        // The coordinator decides (kill and restart, inert, or abort);
                        // meanwhile the module is a passive block.
                        tracing::warn!(
                            id,
                            episode,
                            step,
                            alive,
                            "agent silent past the turn timeout; inert"
                        );
                        let msg = WorldToCoordinator::AgentSilent {
                            module: id,
                            episode,
                        };
                        self.t.send_ctrl(
                            Peer::Coordinator,
                            &encode(Direction::WorldToCoordinator, &msg),
                        )?;
                        self.inert[id as usize] = true;
                        bail!(InertNow);
                    }
                    bail!(
                        "agent {id} did not act in episode {episode} step {step} within {:?} ({})",
                        self.turn_timeout,
                        if alive {
                            "alive but silent"
                        } else {
                            "its process is gone"
                        }
                    );
                }
                continue;
            };
            match msg {
                Incoming::Hot(f) => match AgentToWorld::decode(&f, self.cfg.actions.count()) {
                    Ok(AgentToWorld::Act {
                        module,
                        episode: e,
                        step: s,
                        action,
                    }) if module == id && e == episode && s == step => {
                        return Ok(action);
                    }
                    other => {
                        self.refused += 1;
                        tracing::warn!(
                            ?other,
                            expected = id,
                            "request refused: not this module's turn"
                        );
                    }
                },
                Incoming::Ctrl(bytes) => {
                    match decode::<CoordinatorToWorld>(Direction::CoordinatorToWorld, &bytes) {
                        Ok(CoordinatorToWorld::Shutdown) => {
                            bail!("shut down by the coordinator mid-episode")
                        }
                        Ok(CoordinatorToWorld::SetInert { module, inert })
                            if (module as usize) < self.inert.len() =>
                        {
                            self.inert[module as usize] = inert;
                            if inert && module == id {
                                bail!(InertNow);
                            }
                        }
                        Ok(other) => tracing::warn!(?other, "control message mid-episode ignored"),
                        Err(e) => bail!("bad control message from the coordinator: {e}"),
                    }
                }
            }
        }
    }
}

/// Raised inside `await_act` when the awaited module was made inert.
#[derive(Debug)]
struct InertNow;

impl std::fmt::Display for InertNow {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("the module was made inert")
    }
}

impl std::error::Error for InertNow {}
