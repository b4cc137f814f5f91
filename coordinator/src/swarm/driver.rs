//! The coordinator's side of a swarm run: spawn, register, run episodes (reset, run,
//! reward, update), collect policies, stop everyone, leave nothing behind.

use super::supervisor::{bin_dir, Event, Supervisor};
use crate::checkpoint::{self, Checkpoint};
use crate::engine::EpisodeResult;
use crate::output::{curve_csv_events, RunDir};
use crate::train::CheckpointOptions;
use crate::train::{progress_bar, smoothed, Summary};
use agent::agent_loop::{from_wire, to_wire};
use agent::SparseCounts;
use anyhow::{bail, Context, Result};
use shared::config::{Algorithm, Learning, RunConfig};
use shared::messages::agent_to_coordinator::AgentToCoordinator;
use shared::messages::coordinator_to_agent::CoordinatorToAgent;
use shared::messages::coordinator_to_world::CoordinatorToWorld;
use shared::messages::world_to_coordinator::WorldToCoordinator;
use shared::messages::{decode, direction_of, encode, DecodeError, Direction};
use shared::transport::{ipc, Incoming, IpcOptions, IpcTransport, Peer, SwarmLayout, Transport};
use std::time::{Duration, Instant};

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
    /// The run's iceoryx2 namespace (default: a fresh unique id).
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
    /// An agent that owes a message and stays silent this long is taken for dead (killed).
    pub agent_timeout: Duration,
    /// Test-only fault injection: (module, `agent --misbehave` spec) for the first process
    /// of that module (a restarted agent behaves).
    pub misbehave: Vec<(u32, String)>,
}

impl Default for SwarmOptions {
    fn default() -> Self {
        SwarmOptions {
            run_id: None,
            start_timeout: Duration::from_secs(60),
            step_timeout: Duration::from_secs(30),
            checkpoints: CheckpointOptions::default(),
            on_agent_failure: OnAgentFailure::Restart,
            restart_budget: 3,
            agent_timeout: Duration::from_secs(2),
            misbehave: Vec::new(),
        }
    }
}

/// A message from upstream (the world or an agent), or the news that an agent died.
enum Up {
    World(WorldToCoordinator),
    Agent(AgentToCoordinator),
    Died(u32, String),
}

/// How to start an agent process.
struct SpawnSpec {
    bins: std::path::PathBuf,
    logs: std::path::PathBuf,
    common: Vec<String>,
}

struct Driver {
    t: IpcTransport,
    sup: Supervisor,
    n: u32,
    step_timeout: Duration,
    interrupted: bool,
    layout: SwarmLayout,
    on_failure: OnAgentFailure,
    restart_budget: u32,
    agent_timeout: Duration,
    /// Modules whose agent is gone (inert in the world until restarted).
    dead: Vec<bool>,
    /// Restarts so far, by module.
    restarts: Vec<u32>,
    /// What happened in the current episode (the `event` column).
    events: Vec<String>,
    /// Control messages refused (undecodable).
    refused: u64,
    spawn: Option<SpawnSpec>,
    /// The last checkpoint written or resumed from.
    last_checkpoint: Option<Checkpoint>,
}

fn unix_ms() -> u128 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_millis())
        .unwrap_or(0)
}

impl Driver {
    /// The next upstream message within `patience` (`None` if none came), watching the
    /// children and the user meanwhile.
    fn poll(&mut self, what: &str, patience: Duration) -> Result<Option<Up>> {
        let started = Instant::now();
        loop {
            while let Ok(ev) = self.sup.events.try_recv() {
                match ev {
                    Event::Interrupted => {
                        tracing::warn!("interrupted: stopping after this episode");
                        self.interrupted = true;
                    }
                    Event::Exited {
                        who: Peer::Agent(i),
                        pid,
                        status,
                        ..
                    } => {
                        if self.sup.pid(Peer::Agent(i)) == Some(pid) {
                            return Ok(Some(Up::Died(i, format!("pid {pid} exited: {status}"))));
                        }
                    }
                    Event::Exited {
                        who, pid, status, ..
                    } => {
                        let who = if who == Peer::World {
                            "the world-server".to_string()
                        } else {
                            who.to_string()
                        };
                        bail!("{who} (pid {pid}) exited unexpectedly ({status}) while the coordinator waited for {what}; the run can be continued with --resume");
                    }
                }
            }
            if let Some(msg) = self.t.recv(Duration::from_millis(20))? {
                match msg {
                    Incoming::Ctrl(bytes) => {
                        let dir = direction_of(&bytes);
                        let up = if dir == Some(Direction::WorldToCoordinator as u8) {
                            decode(Direction::WorldToCoordinator, &bytes).map(Up::World)
                        } else {
                            decode(Direction::AgentToCoordinator, &bytes).map(Up::Agent)
                        };
                        match up {
                            Ok(u) => return Ok(Some(u)),
                            Err(e @ DecodeError::Version { .. }) => {
                                bail!("a process of the run speaks another protocol: {e}")
                            }
                            Err(e) => {
                                self.refused += 1;
                                tracing::warn!(error = %e, "undecodable control message refused");
                            }
                        }
                    }
                    Incoming::Hot(f) => {
                        tracing::warn!(?f, "hot frame sent to the coordinator; ignored")
                    }
                }
            }
            if started.elapsed() > patience {
                return Ok(None);
            }
        }
    }

    /// The next upstream message, or an error after the step timeout.
    fn next(&mut self, what: &str) -> Result<Up> {
        match self.poll(what, self.step_timeout)? {
            Some(u) => Ok(u),
            None => bail!(
                "no progress for {:?} while waiting for {what}",
                self.step_timeout
            ),
        }
    }

    fn living(&self) -> impl Iterator<Item = u32> + '_ {
        (0..self.n).filter(|&i| !self.dead[i as usize])
    }

    /// Agent `i` died (or was killed for silence): by the failure policy, stop, or make
    /// its module inert in the world.
    fn on_death(&mut self, i: u32, why: &str) -> Result<()> {
        if self.dead[i as usize] {
            return Ok(());
        }
        self.dead[i as usize] = true;
        tracing::warn!(
            module = i,
            detected_unix_ms = unix_ms() as u64,
            "agent {i} failed: {why}"
        );
        eprintln!(
            "coordinator: agent {i} failed ({why}) at unix ms {}",
            unix_ms()
        );
        if self.on_failure == OnAgentFailure::Abort {
            bail!("agent {i} failed ({why}); --on-agent-failure abort: stopping the run");
        }
        self.events.push(format!("agent-{i}-died"));
        self.to_world(&CoordinatorToWorld::SetInert {
            module: i,
            inert: true,
        })
    }

    /// The world says agent `i` let its turn pass the timeout: it is failed (and killed).
    fn silent(&mut self, i: u32, episode: u32) -> Result<()> {
        if i >= self.n {
            tracing::warn!(module = i, "silence reported for an unknown module");
            return Ok(());
        }
        self.kill_silent(&[i], &format!("its turn in episode {episode}"));
        self.on_death(i, "silent past the turn timeout")
    }

    /// Kills the agents of `who` that owe a message and stayed silent.
    fn kill_silent(&mut self, who: &[u32], what: &str) {
        for &i in who {
            tracing::warn!(
                module = i,
                "agent {i} silent for {:?} while the coordinator waited for {what}; killing it",
                self.agent_timeout
            );
            self.sup.signal(Peer::Agent(i), 9);
        }
    }

    fn to_agents(&mut self, msg: &CoordinatorToAgent) -> Result<()> {
        let bytes = encode(Direction::CoordinatorToAgent, msg);
        for i in 0..self.n {
            if self.dead[i as usize] {
                continue;
            }
            self.t
                .send_ctrl(Peer::Agent(i), &bytes)
                .with_context(|| format!("sending to agent {i}"))?;
        }
        Ok(())
    }

    fn tell_agent(&mut self, i: u32, msg: &CoordinatorToAgent) -> Result<()> {
        self.t
            .send_ctrl(Peer::Agent(i), &encode(Direction::CoordinatorToAgent, msg))
            .with_context(|| format!("sending to agent {i}"))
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
            if self.interrupted {
                bail!("interrupted during start-up");
            }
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
                    self.tell_agent(module, &CoordinatorToAgent::Welcome)?;
                }
                Up::Died(i, why) => bail!("agent {i} died during start-up ({why})"),
                Up::World(m) => {
                    bail!("unexpected message from the world-server during start-up: {m:?}")
                }
                Up::Agent(m) => bail!("unexpected message from an agent during start-up: {m:?}"),
            }
        }
        Ok(())
    }

    /// Collects one message of each living agent that `pick` accepts (`pick` returns the
    /// module it came from), taking a silent one for dead after the agent timeout.
    fn collect<T>(
        &mut self,
        what: &str,
        pick: impl FnMut(AgentToCoordinator) -> std::result::Result<(u32, T), AgentToCoordinator>,
    ) -> Result<Vec<Option<T>>> {
        let all: Vec<u32> = (0..self.n).collect();
        self.collect_from(&all, what, pick)
    }

    /// As [`Driver::collect`], from the living agents among `from` only.
    fn collect_from<T>(
        &mut self,
        from: &[u32],
        what: &str,
        mut pick: impl FnMut(AgentToCoordinator) -> std::result::Result<(u32, T), AgentToCoordinator>,
    ) -> Result<Vec<Option<T>>> {
        let mut got: Vec<Option<T>> = (0..self.n).map(|_| None).collect();
        let mut killed = vec![false; self.n as usize];
        loop {
            let waiting: Vec<u32> = self
                .living()
                .filter(|&i| from.contains(&i) && got[i as usize].is_none())
                .collect();
            if waiting.is_empty() {
                return Ok(got);
            }
            match self.poll(what, self.agent_timeout)? {
                None => {
                    let fresh: Vec<u32> = waiting
                        .into_iter()
                        .filter(|&i| !std::mem::replace(&mut killed[i as usize], true))
                        .collect();
                    if fresh.is_empty() {
                        bail!("agents killed for silence did not exit while waiting for {what}");
                    }
                    self.kill_silent(&fresh, what);
                }
                Some(Up::Died(i, why)) => self.on_death(i, &why)?,
                Some(Up::Agent(AgentToCoordinator::Problem { module, message })) => {
                    bail!("agent {module}: {message}")
                }
                Some(Up::Agent(m)) => match pick(m) {
                    Ok((i, v)) if i < self.n && !self.dead[i as usize] => {
                        got[i as usize].get_or_insert(v);
                    }
                    Ok((i, _)) => {
                        tracing::warn!(module = i, "message from a dead or unknown module ignored")
                    }
                    Err(m) => {
                        tracing::warn!(?m, "unexpected message while waiting for {what}; ignored")
                    }
                },
                Some(Up::World(WorldToCoordinator::AgentSilent { module, episode })) => {
                    self.silent(module, episode)?
                }
                Some(Up::World(m)) => bail!(
                    "unexpected message from the world-server while waiting for {what}: {m:?}"
                ),
            }
        }
    }

    /// One episode: the world runs it, the agents learn from its reward.
    fn episode(&mut self, cfg: &RunConfig, e: u32, beta: f64) -> Result<EpisodeResult> {
        let dead_before = self.dead.iter().filter(|&&d| d).count() as u64;
        self.to_world(&CoordinatorToWorld::RunEpisode {
            episode: e,
            modules: self.n,
            beta,
        })?;
        let (episode, modules, sum_x_start, sum_x_end, moves, failed, requests) = loop {
            match self.next("the world to finish the episode")? {
                Up::World(WorldToCoordinator::EpisodeDone {
                    episode,
                    modules,
                    sum_x_start,
                    sum_x_end,
                    moves,
                    failed,
                    requests,
                }) => {
                    break (
                        episode,
                        modules,
                        sum_x_start,
                        sum_x_end,
                        moves,
                        failed,
                        requests,
                    )
                }
                Up::Died(i, why) => self.on_death(i, &why)?,
                Up::World(WorldToCoordinator::AgentSilent { module, episode }) => {
                    self.silent(module, episode)?
                }
                Up::World(WorldToCoordinator::Problem { message }) => {
                    bail!("world-server: {message}")
                }
                Up::World(m) => bail!("unexpected message from the world-server: {m:?}"),
                Up::Agent(AgentToCoordinator::Problem { module, message }) => {
                    bail!("agent {module}: {message}")
                }
                Up::Agent(m) => bail!("unexpected message from an agent mid-episode: {m:?}"),
            }
        };
        if episode != e {
            bail!("the world-server finished episode {episode}, expected {e}");
        }
        let living = u64::from(self.n) - dead_before;
        if self.events.is_empty() && requests != living * u64::from(cfg.steps) {
            bail!(
                "episode {e}: the world answered {requests} action requests, expected {living} x {}",
                cfg.steps
            );
        }
        let reward = (sum_x_end - sum_x_start) as f64 / f64::from(modules);
        self.to_agents(&CoordinatorToAgent::EpisodeEnd { episode: e, reward })?;
        if cfg.learning == Learning::Pooled {
            let parts = self.collect("the agents' counters", |m| match m {
                AgentToCoordinator::Counts {
                    module,
                    episode,
                    counts,
                } if episode == e => Ok((module, from_wire(counts))),
                other => Err(other),
            })?;
            let obs = cfg.observation.count();
            let sum = SparseCounts::sum(parts.iter().flatten(), obs, cfg.actions.count());
            self.to_agents(&CoordinatorToAgent::PooledUpdate {
                episode: e,
                reward,
                counts: to_wire(&sum),
            })?;
        }
        let updates = self.collect("the agents' updates", |m| match m {
            AgentToCoordinator::Updated {
                module,
                episode,
                checksum,
                moved,
            } if episode == e => Ok((module, (checksum, moved))),
            other => Err(other),
        })?;
        let got: Vec<(u64, u64)> = updates.into_iter().flatten().collect();
        let agents_moved: u64 = got.iter().map(|g| g.1).sum();
        if cfg.execution == shared::config::Execution::Async
            && self.events.is_empty()
            && agents_moved != moves
        {
            bail!("episode {e}: the world applied {moves} moves, the agents were told of {agents_moved}");
        }
        if cfg.learning == Learning::Pooled && got.windows(2).any(|w| w[0].0 != w[1].0) {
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

    /// Every learner's and the world's state after `done` episodes (`None` while a module
    /// is inert: its stream is gone with its process).
    fn checkpoint(
        &mut self,
        cfg: &RunConfig,
        done: u32,
        rows: &[EpisodeResult],
        events: &[String],
    ) -> Result<Option<Checkpoint>> {
        if self.dead.iter().any(|&d| d) {
            tracing::warn!("a module is inert: no checkpoint after episode {done}");
            return Ok(None);
        }
        self.to_agents(&CoordinatorToAgent::DumpState { episode: done })?;
        let states = self.collect("the agents' states", |m| match m {
            AgentToCoordinator::State {
                module,
                policy,
                rng,
                ..
            } => Ok((module, (policy, rng))),
            other => Err(other),
        })?;
        if states.iter().any(Option::is_none) {
            tracing::warn!(
                "an agent failed during the checkpoint after episode {done}: none written"
            );
            return Ok(None);
        }
        self.to_world(&CoordinatorToWorld::DumpRng)?;
        let world_rng = self.world_rng("its generator state")?;
        let mut policies = Vec::new();
        let mut module_rngs = Vec::new();
        for (i, (policy, rng)) in states.into_iter().flatten().enumerate() {
            if i == 0 || cfg.learning == Learning::Independent {
                policies.push(policy);
            }
            module_rngs.push(rng);
        }
        let ck = Checkpoint {
            config_toml: cfg.to_toml(),
            episodes_done: done,
            policies,
            module_rngs,
            world_rng,
            curve: checkpoint::rows_of(rows, events),
        };
        Ok(Some(ck))
    }

    /// The world's answer `Rng`.
    fn world_rng(&mut self, what: &str) -> Result<Vec<u8>> {
        loop {
            match self.next(&format!("the world-server's {what}"))? {
                Up::World(WorldToCoordinator::Rng { rng }) => return Ok(rng),
                Up::Died(i, why) => self.on_death(i, &why)?,
                Up::World(WorldToCoordinator::Problem { message }) => {
                    bail!("world-server: {message}")
                }
                Up::World(m) => bail!("unexpected message from the world-server: {m:?}"),
                Up::Agent(m) => tracing::warn!(?m, "unexpected agent message ignored"),
            }
        }
    }

    /// Puts a checkpoint's state into the freshly started processes.
    fn restore(&mut self, cfg: &RunConfig, ck: &Checkpoint) -> Result<()> {
        for i in 0..self.n {
            let policy = match cfg.learning {
                Learning::Pooled => ck.policies.first(),
                Learning::Independent => ck.policies.get(i as usize),
            }
            .cloned()
            .context("the checkpoint lacks a policy")?;
            let rng = ck.module_rngs[i as usize].clone();
            self.tell_agent(i, &CoordinatorToAgent::RestoreState { policy, rng })?;
        }
        let got = self.collect("the agents to restore their state", |m| match m {
            AgentToCoordinator::Restored { module } => Ok((module, ())),
            other => Err(other),
        })?;
        if got.iter().any(Option::is_none) {
            bail!("an agent failed while restoring the checkpoint");
        }
        self.to_world(&CoordinatorToWorld::RestoreRng {
            rng: ck.world_rng.clone(),
        })?;
        let back = self.world_rng("restored generator state")?;
        if back != ck.world_rng {
            bail!("the world-server did not take the checkpoint's generator state");
        }
        Ok(())
    }

    /// After an episode in which agents died: restart them (policy `restart`, within the
    /// budget, with backoff) or leave their modules inert.
    fn after_failures(&mut self, cfg: &RunConfig, beta: f64) -> Result<()> {
        if self.on_failure != OnAgentFailure::Restart {
            if !self.events.is_empty() {
                self.events.push("inert".into());
            }
            return Ok(());
        }
        for i in 0..self.n {
            if !self.dead[i as usize] {
                continue;
            }
            if self.restarts[i as usize] >= self.restart_budget {
                if !self.events.iter().any(|e| e.contains("budget")) {
                    self.events.push(format!("agent-{i}-budget-spent:inert"));
                }
                continue;
            }
            match self.restart_agent(cfg, i, beta) {
                Ok(()) => self.events.push(format!("agent-{i}-restarted")),
                Err(e) => {
                    tracing::warn!(module = i, error = %format!("{e:#}"), "restart failed; module stays inert");
                    self.events.push(format!("agent-{i}-restart-failed:inert"));
                }
            }
        }
        Ok(())
    }

    fn restart_agent(&mut self, cfg: &RunConfig, i: u32, beta: f64) -> Result<()> {
        let k = self.restarts[i as usize];
        self.restarts[i as usize] += 1;
        std::thread::sleep(Duration::from_millis(100u64 << k.min(6)));
        if let Err(e) = ipc::cleanup_dead_nodes(&self.layout) {
            tracing::warn!(error = %e, "cleanup of dead nodes failed");
        }
        let spec = self.spawn.as_ref().context("no spawn specification")?;
        let mut args = spec.common.clone();
        args.extend(["--module".to_string(), i.to_string()]);
        let program = spec.bins.join("agent");
        let log = spec.logs.join(format!("agent-{i}.restart-{}.log", k + 1));
        let _ = spec;
        let pid = self.sup.spawn(Peer::Agent(i), &program, &args, &log)?;
        let started = Instant::now();
        loop {
            if started.elapsed() > Duration::from_secs(20) {
                bail!("restarted agent {i} did not register");
            }
            match self.poll("a restarted agent to register", Duration::from_secs(1))? {
                Some(Up::Agent(AgentToCoordinator::Hello { module, pid: p }))
                    if module == i && p == pid =>
                {
                    break
                }
                Some(Up::Died(j, why)) if j == i => bail!("restarted agent {i} died: {why}"),
                Some(Up::Died(j, why)) => self.on_death(j, &why)?,
                Some(Up::Agent(m)) => tracing::warn!(?m, "unexpected message during a restart"),
                Some(Up::World(m)) => {
                    tracing::warn!(?m, "unexpected world message during a restart")
                }
                None => {}
            }
        }
        self.tell_agent(i, &CoordinatorToAgent::Welcome)?;
        // The policy: pooled, the live pooled one (from any living agent); else the last
        // checkpoint's, else the initial one. The stream: the last checkpoint's.
        let mut policy = None;
        if cfg.learning == Learning::Pooled {
            let live = self.living().find(|&j| j != i);
            if let Some(j) = live {
                self.tell_agent(j, &CoordinatorToAgent::DumpState { episode: 0 })?;
                let st = self.collect_one(j, "a live agent's state")?;
                policy = st.map(|(p, _)| p);
            }
        }
        let ck = self.last_checkpoint.as_ref();
        if policy.is_none() {
            policy = ck.and_then(|c| match cfg.learning {
                Learning::Pooled => c.policies.first().cloned(),
                Learning::Independent => c.policies.get(i as usize).cloned(),
            });
        }
        let policy = match policy {
            Some(p) => p,
            None => agent::init::initial_policy(cfg)?
                .to_file(beta, "initial")
                .to_bytes(),
        };
        let rng = ck
            .and_then(|c| c.module_rngs.get(i as usize).cloned())
            .unwrap_or_else(|| {
                shared::rng::save_state(&shared::rng::stream(
                    cfg.seed,
                    shared::rng::Stream::Module(i),
                ))
            });
        self.dead[i as usize] = false;
        self.tell_agent(i, &CoordinatorToAgent::RestoreState { policy, rng })?;
        let got = self.collect_one_restored(i)?;
        if !got {
            bail!("restarted agent {i} did not restore its state");
        }
        self.to_world(&CoordinatorToWorld::SetInert {
            module: i,
            inert: false,
        })?;
        tracing::warn!(module = i, pid, "agent {i} restarted");
        Ok(())
    }

    /// Agent `j`'s `State` answer.
    fn collect_one(&mut self, j: u32, what: &str) -> Result<Option<(Vec<u8>, Vec<u8>)>> {
        let started = Instant::now();
        while started.elapsed() < self.agent_timeout * 2 {
            match self.poll(what, self.agent_timeout)? {
                Some(Up::Agent(AgentToCoordinator::State {
                    module,
                    policy,
                    rng,
                    ..
                })) if module == j => return Ok(Some((policy, rng))),
                Some(Up::Died(k, why)) => self.on_death(k, &why)?,
                Some(m) => tracing::warn!(what = describe(&m), "unexpected message ignored"),
                None => {}
            }
        }
        Ok(None)
    }

    fn collect_one_restored(&mut self, i: u32) -> Result<bool> {
        let started = Instant::now();
        while started.elapsed() < self.agent_timeout * 2 {
            match self.poll("a restarted agent's state", self.agent_timeout)? {
                Some(Up::Agent(AgentToCoordinator::Restored { module })) if module == i => {
                    return Ok(true)
                }
                Some(Up::Died(k, why)) => self.on_death(k, &why)?,
                Some(m) => tracing::warn!(what = describe(&m), "unexpected message ignored"),
                None => {}
            }
        }
        Ok(false)
    }

    /// Asks agents to write their policies; waits for them. A module whose agent is gone
    /// gets its policy from the last checkpoint (independent learners), or none.
    fn save_policies(&mut self, cfg: &RunConfig, dir: &RunDir, beta: f64) -> Result<()> {
        let note = format!("{} seed {} (swarm)", cfg.algorithm.name(), cfg.seed);
        let which: Vec<u32> = match cfg.learning {
            Learning::Pooled => self.living().take(1).collect(),
            Learning::Independent => (0..self.n).collect(),
        };
        std::fs::create_dir_all(dir.path("policies")).context("creating policies/")?;
        let mut asked = Vec::new();
        for &i in &which {
            let path = if cfg.learning == Learning::Pooled {
                dir.path("policy.bin")
            } else {
                dir.path(&format!("policies/module-{i}.bin"))
            };
            if self.dead[i as usize] {
                match self
                    .last_checkpoint
                    .as_ref()
                    .and_then(|c| c.policies.get(i as usize))
                {
                    Some(bytes) => {
                        let bytes = bytes.clone();
                        dir.write(&format!("policies/module-{i}.bin"), &bytes)?
                    }
                    None => tracing::warn!(
                        module = i,
                        "module inert and no checkpoint: no policy saved"
                    ),
                }
                continue;
            }
            let path = std::path::absolute(&path).unwrap_or(path);
            let msg = CoordinatorToAgent::SavePolicy {
                path: path.display().to_string(),
                beta,
                note: note.clone(),
            };
            self.tell_agent(i, &msg)?;
            asked.push(i);
        }
        let got = self.collect_from(&asked, "the agents to save their policies", |m| match m {
            AgentToCoordinator::Saved { module, .. } => Ok((module, ())),
            other => Err(other),
        })?;
        if asked
            .iter()
            .any(|&i| got[i as usize].is_none() && !self.dead[i as usize])
        {
            bail!("an agent did not save its policy");
        }
        if cfg.learning == Learning::Independent && dir.path("policies/module-0.bin").exists() {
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
        Up::Died(i, why) => format!("agent {i} died: {why}"),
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
    let resumed = if opts.checkpoints.resume {
        let path = dir.path(checkpoint::FILE_NAME);
        let name = path.display().to_string();
        let ck = Checkpoint::load(&path)?;
        ck.expect_run(&cfg.to_toml(), n, &name)?;
        Some(ck)
    } else {
        dir.write("run.toml", cfg.to_toml().as_bytes())?;
        None
    };
    let config_path = std::path::absolute(dir.path("run.toml")).context("resolving run.toml")?;
    let run_id = opts
        .run_id
        .clone()
        .unwrap_or_else(|| shared::transport::unique_run_id("swarm"));
    let layout: SwarmLayout = shared::messages::layout_for(&run_id, n, cfg);
    // Stale resources of a crashed earlier run under this id go first.
    match ipc::cleanup_dead_nodes(&layout) {
        Ok(r) => tracing::debug!(?r, "dead nodes cleaned up"),
        Err(e) => tracing::warn!(error = %e, "cleanup of dead nodes failed"),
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
        layout: layout.clone(),
        on_failure: opts.on_agent_failure,
        restart_budget: opts.restart_budget,
        agent_timeout: opts.agent_timeout,
        dead: vec![false; n as usize],
        restarts: vec![0; n as usize],
        events: Vec::new(),
        refused: 0,
        spawn: None,
        last_checkpoint: None,
    };
    let result = drive(&mut d, cfg, dir, &config_path, &run_id, opts, resumed);
    // Stop everyone, whatever happened.
    let _ = d.to_world(&CoordinatorToWorld::Shutdown);
    let _ = d.to_agents(&CoordinatorToAgent::Shutdown);
    let Driver {
        t, sup, refused, ..
    } = d;
    if refused > 0 {
        tracing::warn!(refused, "undecodable control messages were refused");
    }
    sup.finish(Duration::from_secs(5));
    drop(t);
    match ipc::remove_run_resources(&layout) {
        Ok(k) => tracing::debug!(removed = k, "run resources removed"),
        Err(e) => tracing::warn!(error = %e, "could not remove the run's resources"),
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
    resumed: Option<Checkpoint>,
) -> Result<Summary> {
    let bins = bin_dir()?;
    let logs = dir.path("logs");
    std::fs::create_dir_all(&logs).with_context(|| format!("creating {}", logs.display()))?;
    let n = d.n;
    let common = vec![
        "--run-id".to_string(),
        run_id.to_string(),
        "--agents".into(),
        n.to_string(),
        "--config".into(),
        config_path.display().to_string(),
    ];
    d.sup.spawn(
        Peer::World,
        &bins.join("world-server"),
        &[
            vec!["serve".to_string()],
            common.clone(),
            vec![
                "--turn-timeout-ms".into(),
                opts.agent_timeout.as_millis().to_string(),
            ],
        ]
        .concat(),
        &logs.join("world.log"),
    )?;
    for i in 0..d.n {
        let mut args = [common.clone(), vec!["--module".into(), i.to_string()]].concat();
        for (_, how) in opts.misbehave.iter().filter(|(m, _)| *m == i) {
            args.extend(["--misbehave".to_string(), how.clone()]);
        }
        d.sup.spawn(
            Peer::Agent(i),
            &bins.join("agent"),
            &args,
            &logs.join(format!("agent-{i}.log")),
        )?;
    }
    d.spawn = Some(SpawnSpec {
        bins: bins.clone(),
        logs: logs.clone(),
        common,
    });
    let saved = d.step_timeout;
    d.step_timeout = opts.start_timeout;
    d.register()?;
    d.step_timeout = saved;

    let (mut rows, mut events) = (Vec::new(), Vec::new());
    let mut first = 0;
    if let Some(ck) = resumed {
        d.restore(cfg, &ck)?;
        (rows, events) = ck.rows();
        first = ck.episodes_done;
        tracing::info!(episodes_done = first, "resumed");
        d.last_checkpoint = Some(ck);
    }
    let ck_path = dir.path(checkpoint::FILE_NAME);
    let every = opts.checkpoints.every;
    let pb = progress_bar(
        u64::from(cfg.episodes),
        &format!("swarm {}", cfg.algorithm.name()),
    );
    pb.set_position(u64::from(first));
    let t0 = Instant::now();
    let mut result = Ok(());
    for e in first..cfg.episodes {
        if d.interrupted {
            break;
        }
        let beta = cfg.beta.at(e, cfg.episodes);
        d.events.clear();
        let outcome = d
            .episode(cfg, e, beta)
            .and_then(|r| d.after_failures(cfg, beta).map(|()| r));
        match outcome {
            Ok(r) => {
                rows.push(r);
                events.push(d.events.join(";"));
            }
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
        let done = e + 1;
        let periodic = every > 0 && done % every == 0 && done < cfg.episodes;
        if periodic || (d.interrupted && done < cfg.episodes) {
            match d.checkpoint(cfg, done, &rows, &events) {
                Ok(Some(ck)) => {
                    ck.save(&ck_path).context("writing the checkpoint")?;
                    dir.write("curve.csv", curve_csv_events(&rows, &events).as_bytes())?;
                    d.last_checkpoint = Some(ck);
                }
                Ok(None) => {}
                Err(err) => {
                    result = Err(err.context(format!("checkpoint after episode {done}")));
                    break;
                }
            }
        }
    }
    pb.finish_and_clear();
    let seconds = t0.elapsed().as_secs_f64();
    // The curve so far is kept even when the run stopped early.
    dir.write("curve.csv", curve_csv_events(&rows, &events).as_bytes())?;
    dir.write(
        "timings.csv",
        format!(
            "what,seconds\ntotal,{seconds:.6}\nper_episode,{:.9}\n",
            seconds / rows.len().max(1) as f64
        )
        .as_bytes(),
    )?;
    result?;
    if d.interrupted && (rows.len() as u32) < cfg.episodes {
        bail!(
            "interrupted after {} episodes; checkpoint written, continue with --resume {}",
            rows.len(),
            dir.dir.display()
        );
    }
    let done = rows.len() as u32;
    if let Some(ck) = d.checkpoint(cfg, done, &rows, &events)? {
        ck.save(&ck_path).context("writing the final checkpoint")?;
        d.last_checkpoint = Some(ck);
    }
    let beta = cfg.beta.at(cfg.episodes.saturating_sub(1), cfg.episodes);
    d.save_policies(cfg, dir, beta)?;
    Ok(Summary::of(&rows, seconds))
}
