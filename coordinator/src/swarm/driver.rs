//! The coordinator's side of a swarm run: spawn, register, run episodes (reset, run,
//! reward, update), collect policies, stop everyone, leave nothing behind.

use super::supervisor::{bin_dir, Event, Supervisor};
use crate::engine::EpisodeResult;
use crate::output::{curve_csv, RunDir};
use crate::train::{progress_bar, smoothed, Summary};
use agent::agent_loop::{from_wire, to_wire};
use agent::SparseCounts;
use anyhow::{anyhow, bail, Context, Result};
use shared::config::{Algorithm, Learning, RunConfig};
use shared::messages::agent_to_coordinator::AgentToCoordinator;
use shared::messages::coordinator_to_agent::CoordinatorToAgent;
use shared::messages::coordinator_to_world::CoordinatorToWorld;
use shared::messages::world_to_coordinator::WorldToCoordinator;
use shared::messages::{decode, direction_of, encode, Direction};
use shared::transport::{ipc, Incoming, IpcOptions, IpcTransport, Peer, SwarmLayout, Transport};
use std::time::{Duration, Instant};

/// Options of a swarm run beyond its configuration.
#[derive(Clone, Debug)]
pub struct SwarmOptions {
    /// The run's iceoryx2 namespace (default: a fresh unique id).
    pub run_id: Option<String>,
    /// How long to wait for every process to register.
    pub start_timeout: Duration,
    /// How long a step of the protocol may take before the run is declared stuck.
    pub step_timeout: Duration,
}

impl Default for SwarmOptions {
    fn default() -> Self {
        SwarmOptions {
            run_id: None,
            start_timeout: Duration::from_secs(60),
            step_timeout: Duration::from_secs(30),
        }
    }
}

/// A message from upstream (the world or an agent).
enum Up {
    World(WorldToCoordinator),
    Agent(AgentToCoordinator),
}

struct Driver {
    t: IpcTransport,
    sup: Supervisor,
    n: u32,
    step_timeout: Duration,
    interrupted: bool,
}

impl Driver {
    /// The next upstream message, watching the children and the user meanwhile.
    fn next(&mut self, what: &str) -> Result<Up> {
        let started = Instant::now();
        loop {
            if let Ok(ev) = self.sup.events.try_recv() {
                match ev {
                    Event::Interrupted => {
                        self.interrupted = true;
                        bail!("interrupted while waiting for {what}");
                    }
                    Event::Exited {
                        who, pid, status, ..
                    } => {
                        bail!("{who} (pid {pid}) exited unexpectedly ({status}) while the coordinator waited for {what}");
                    }
                }
            }
            if let Some(msg) = self.t.recv(Duration::from_millis(100))? {
                match msg {
                    Incoming::Ctrl(bytes) => {
                        let dir = direction_of(&bytes);
                        if dir == Some(Direction::WorldToCoordinator as u8) {
                            return Ok(Up::World(decode(Direction::WorldToCoordinator, &bytes)?));
                        }
                        return Ok(Up::Agent(decode(Direction::AgentToCoordinator, &bytes)?));
                    }
                    Incoming::Hot(f) => {
                        tracing::warn!(?f, "hot frame sent to the coordinator; ignored")
                    }
                }
            }
            if started.elapsed() > self.step_timeout {
                bail!(
                    "no progress for {:?} while waiting for {what}",
                    self.step_timeout
                );
            }
        }
    }

    fn to_agents(&mut self, msg: &CoordinatorToAgent) -> Result<()> {
        let bytes = encode(Direction::CoordinatorToAgent, msg);
        for i in 0..self.n {
            self.t
                .send_ctrl(Peer::Agent(i), &bytes)
                .with_context(|| format!("sending to agent {i}"))?;
        }
        Ok(())
    }

    fn to_world(&mut self, msg: &CoordinatorToWorld) -> Result<()> {
        self.t
            .send_ctrl(Peer::World, &encode(Direction::CoordinatorToWorld, msg))
            .context("sending to the world-server")
    }

    /// Waits until the world and every agent said hello, and welcomes them.
    fn register(&mut self) -> Result<()> {
        let mut world = false;
        let mut agents = vec![false; self.n as usize];
        let mut left = self.n as usize + 1;
        while left > 0 {
            match self.next("every process to register")? {
                Up::World(WorldToCoordinator::Hello { modules, .. }) if !world => {
                    if modules != self.n {
                        bail!(
                            "the world-server has {modules} modules, the swarm {}",
                            self.n
                        );
                    }
                    world = true;
                    left -= 1;
                    self.to_world(&CoordinatorToWorld::Welcome)?;
                }
                Up::Agent(AgentToCoordinator::Hello { module, pid })
                    if module < self.n && !agents[module as usize] =>
                {
                    let expected = self.sup.pid(Peer::Agent(module));
                    if expected.is_some_and(|p| p != pid) {
                        bail!("a process (pid {pid}) claims module {module}, which was started as pid {expected:?}");
                    }
                    agents[module as usize] = true;
                    left -= 1;
                    let bytes = encode(Direction::CoordinatorToAgent, &CoordinatorToAgent::Welcome);
                    self.t.send_ctrl(Peer::Agent(module), &bytes)?;
                }
                Up::World(m) => {
                    bail!("unexpected message from the world-server during start-up: {m:?}")
                }
                Up::Agent(m) => bail!("unexpected message from an agent during start-up: {m:?}"),
            }
        }
        Ok(())
    }

    /// One episode: the world runs it, the agents learn from its reward.
    fn episode(&mut self, cfg: &RunConfig, e: u32, beta: f64) -> Result<EpisodeResult> {
        self.to_world(&CoordinatorToWorld::RunEpisode {
            episode: e,
            modules: self.n,
            beta,
        })?;
        let (episode, modules, sum_x_start, sum_x_end, moves, failed, requests) = match self
            .next("the world to finish the episode")?
        {
            Up::World(WorldToCoordinator::EpisodeDone {
                episode,
                modules,
                sum_x_start,
                sum_x_end,
                moves,
                failed,
                requests,
            }) => (
                episode,
                modules,
                sum_x_start,
                sum_x_end,
                moves,
                failed,
                requests,
            ),
            Up::World(WorldToCoordinator::Problem { message }) => bail!("world-server: {message}"),
            Up::World(m) => bail!("unexpected message from the world-server: {m:?}"),
            Up::Agent(AgentToCoordinator::Problem { module, message }) => {
                bail!("agent {module}: {message}")
            }
            Up::Agent(m) => bail!("unexpected message from an agent mid-episode: {m:?}"),
        };
        if episode != e {
            bail!("the world-server finished episode {episode}, expected {e}");
        }
        if requests != u64::from(self.n) * u64::from(cfg.steps) {
            bail!(
                "episode {e}: the world answered {requests} action requests, expected {} x {}",
                self.n,
                cfg.steps
            );
        }
        let reward = (sum_x_end - sum_x_start) as f64 / f64::from(modules);
        self.to_agents(&CoordinatorToAgent::EpisodeEnd { episode: e, reward })?;
        if cfg.learning == Learning::Pooled {
            let mut parts: Vec<Option<SparseCounts>> = vec![None; self.n as usize];
            let mut left = self.n;
            while left > 0 {
                match self.next("the agents' counters")? {
                    Up::Agent(AgentToCoordinator::Counts {
                        module,
                        episode,
                        counts,
                    }) if episode == e && module < self.n => {
                        if parts[module as usize].replace(from_wire(counts)).is_none() {
                            left -= 1;
                        }
                    }
                    Up::Agent(AgentToCoordinator::Problem { module, message }) => {
                        bail!("agent {module}: {message}")
                    }
                    other => bail!(
                        "unexpected message while collecting counters: {}",
                        describe(&other)
                    ),
                }
            }
            let obs = cfg.observation.count();
            let sum = SparseCounts::sum(parts.iter().flatten(), obs, cfg.actions.count());
            self.to_agents(&CoordinatorToAgent::PooledUpdate {
                episode: e,
                reward,
                counts: to_wire(&sum),
            })?;
        }
        let mut checksums = Vec::with_capacity(self.n as usize);
        let mut agents_moved = 0u64;
        let mut seen = vec![false; self.n as usize];
        while checksums.len() < self.n as usize {
            match self.next("the agents' updates")? {
                Up::Agent(AgentToCoordinator::Updated {
                    module,
                    episode,
                    checksum,
                    moved,
                }) if episode == e && module < self.n => {
                    if !std::mem::replace(&mut seen[module as usize], true) {
                        checksums.push(checksum);
                        agents_moved += moved;
                    }
                }
                Up::Agent(AgentToCoordinator::Problem { module, message }) => {
                    bail!("agent {module}: {message}")
                }
                other => bail!(
                    "unexpected message while collecting updates: {}",
                    describe(&other)
                ),
            }
        }
        if cfg.execution == shared::config::Execution::Async && agents_moved != moves {
            bail!("episode {e}: the world applied {moves} moves, the agents were told of {agents_moved}");
        }
        if cfg.learning == Learning::Pooled && checksums.windows(2).any(|w| w[0] != w[1]) {
            bail!("pooled learners diverged after episode {e}: their parameters differ");
        }
        Ok(EpisodeResult {
            episode: e,
            modules,
            reward,
            moves,
            failed,
        })
    }

    /// Asks agents to write their policies; waits for them.
    fn save_policies(&mut self, cfg: &RunConfig, dir: &RunDir, beta: f64) -> Result<()> {
        let note = format!("{} seed {} (swarm)", cfg.algorithm.name(), cfg.seed);
        let which: Vec<u32> = match cfg.learning {
            Learning::Pooled => vec![0],
            Learning::Independent => (0..self.n).collect(),
        };
        std::fs::create_dir_all(dir.path("policies")).context("creating policies/")?;
        for &i in &which {
            let path = if cfg.learning == Learning::Pooled {
                dir.path("policy.bin")
            } else {
                dir.path(&format!("policies/module-{i}.bin"))
            };
            let path = std::path::absolute(&path).unwrap_or(path);
            let msg = CoordinatorToAgent::SavePolicy {
                path: path.display().to_string(),
                beta,
                note: note.clone(),
            };
            self.t
                .send_ctrl(Peer::Agent(i), &encode(Direction::CoordinatorToAgent, &msg))?;
        }
        let mut left = which.len();
        while left > 0 {
            match self.next("the agents to save their policies")? {
                Up::Agent(AgentToCoordinator::Saved { .. }) => left -= 1,
                Up::Agent(AgentToCoordinator::Problem { module, message }) => {
                    bail!("agent {module}: {message}")
                }
                other => bail!(
                    "unexpected message while saving policies: {}",
                    describe(&other)
                ),
            }
        }
        if cfg.learning == Learning::Independent {
            std::fs::copy(dir.path("policies/module-0.bin"), dir.path("policy.bin"))
                .context("copying module 0's policy to policy.bin")?;
        }
        Ok(())
    }
}

fn describe(u: &Up) -> String {
    match u {
        Up::World(m) => format!("world-server: {m:?}"),
        Up::Agent(m) => format!("agent: {m:?}"),
    }
}

/// Runs `cfg` as a swarm of processes; writes the same files as `coordinator train`.
pub fn run_swarm(cfg: &RunConfig, dir: &RunDir, opts: &SwarmOptions) -> Result<Summary> {
    if cfg.algorithm == Algorithm::Igaps {
        bail!(
            "IGAPS in the swarm is not implemented yet: use `coordinator train --algorithm igaps`"
        );
    }
    let lattice = world::format::initial_lattice(&cfg.robot)?;
    let n = lattice.module_count() as u32;
    // Validate the policy set-up here, where the error is easiest to read.
    agent::init::initial_policy(cfg)?;
    dir.write("run.toml", cfg.to_toml().as_bytes())?;
    let config_path = std::path::absolute(dir.path("run.toml")).context("resolving run.toml")?;
    let run_id = opts
        .run_id
        .clone()
        .unwrap_or_else(|| shared::transport::unique_run_id("swarm"));
    let layout: SwarmLayout = shared::messages::layout_for(&run_id, n, cfg);
    // Stale resources of a crashed earlier run under this id go first.
    if let Err(e) = ipc::cleanup_dead_nodes(&layout) {
        tracing::warn!(error = %e, "cleanup of dead nodes failed");
    }
    let t = IpcTransport::open(&layout, Peer::Coordinator, &IpcOptions::default())
        .context("opening the coordinator's endpoint")?;
    let sup = Supervisor::new()?;
    let mut d = Driver {
        t,
        sup,
        n,
        step_timeout: opts.step_timeout,
        interrupted: false,
    };
    let result = drive(&mut d, cfg, dir, &config_path, &run_id, opts);
    // Stop everyone, whatever happened.
    let _ = d.to_world(&CoordinatorToWorld::Shutdown);
    let _ = d.to_agents(&CoordinatorToAgent::Shutdown);
    let Driver {
        t,
        sup,
        interrupted,
        ..
    } = d;
    sup.finish(Duration::from_secs(5));
    drop(t);
    match ipc::remove_run_resources(&layout) {
        Ok(k) => tracing::debug!(removed = k, "run resources removed"),
        Err(e) => tracing::warn!(error = %e, "could not remove the run's resources"),
    }
    if interrupted {
        return result.and(Err(anyhow!("interrupted")));
    }
    result
}

fn drive(
    d: &mut Driver,
    cfg: &RunConfig,
    dir: &RunDir,
    config_path: &std::path::Path,
    run_id: &str,
    opts: &SwarmOptions,
) -> Result<Summary> {
    let bins = bin_dir()?;
    let logs = dir.path("logs");
    std::fs::create_dir_all(&logs).with_context(|| format!("creating {}", logs.display()))?;
    let n = d.n;
    let common = |extra: Vec<String>| -> Vec<String> {
        let mut v = vec![
            "--run-id".to_string(),
            run_id.to_string(),
            "--agents".into(),
            n.to_string(),
            "--config".into(),
            config_path.display().to_string(),
        ];
        v.extend(extra);
        v
    };
    d.sup.spawn(
        Peer::World,
        &bins.join("world-server"),
        &[vec!["serve".to_string()], common(vec![])].concat(),
        &logs.join("world.log"),
    )?;
    for i in 0..d.n {
        d.sup.spawn(
            Peer::Agent(i),
            &bins.join("agent"),
            &common(vec!["--module".into(), i.to_string()]),
            &logs.join(format!("agent-{i}.log")),
        )?;
    }
    let saved = d.step_timeout;
    d.step_timeout = opts.start_timeout;
    d.register()?;
    d.step_timeout = saved;

    let pb = progress_bar(
        u64::from(cfg.episodes),
        &format!("swarm {}", cfg.algorithm.name()),
    );
    let t0 = Instant::now();
    let mut rows = Vec::with_capacity(cfg.episodes as usize);
    let mut result = Ok(());
    for e in 0..cfg.episodes {
        let beta = cfg.beta.at(e, cfg.episodes);
        match d.episode(cfg, e, beta) {
            Ok(r) => rows.push(r),
            Err(err) => {
                result = Err(err);
                break;
            }
        }
        pb.inc(1);
        if e % 16 == 0 || e + 1 == cfg.episodes {
            pb.set_message(format!(
                "reward (mean of last 100) {:.2}",
                smoothed(&rows, 100)
            ));
        }
    }
    pb.finish_and_clear();
    let seconds = t0.elapsed().as_secs_f64();
    // The curve so far is kept even when the run stopped early.
    dir.write("curve.csv", curve_csv(&rows).as_bytes())?;
    dir.write(
        "timings.csv",
        format!(
            "what,seconds\ntotal,{seconds:.6}\nper_episode,{:.9}\n",
            seconds / rows.len().max(1) as f64
        )
        .as_bytes(),
    )?;
    result?;
    let beta = cfg.beta.at(cfg.episodes.saturating_sub(1), cfg.episodes);
    d.save_policies(cfg, dir, beta)?;
    Ok(Summary::of(&rows, seconds))
}
