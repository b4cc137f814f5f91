//! A swarm run from start to end: its configuration checked, the nodes started and
//! registered (resumed from a checkpoint, IGAPS in its stage), then the common run loop
//! ([`learning::run_loop`]) with the driver running the episodes, and everyone stopped.

use super::driver::Driver;
use super::nodes::{Launch, Nodes, ProcessNodes};
use super::SwarmOptions;
use anyhow::{Context, Result};
use learning::checkpoint::Checkpoint;
use learning::curve::CurveMark;
use learning::engine::EpisodeResult;
use learning::igaps::StagePlan;
use learning::output::RunDir;
use learning::run_loop::{open_curve, run_loop, Episodes, Progress, Resumed, Summary};
use shared::config::RunConfig;
use shared::transport::{Peer, SwarmLayout, Transport};
use std::time::Duration;
use transport_ipc::{self as ipc, IpcOptions, IpcTransport};

/// A run checked before any node starts.
struct Prepared {
    /// Modules of the (target) robot: the swarm's agents.
    agents: u32,
    plan: Option<StagePlan>,
    resumed: Option<Resumed>,
}

impl Prepared {
    /// Checks `cfg` (its robot, policy and IGAPS schedule) and, resuming, the checkpoint
    /// in `dir`; a fresh run writes its `run.toml`.
    fn new(cfg: &RunConfig, dir: &RunDir, opts: &SwarmOptions) -> Result<Prepared> {
        let lattice = world::format::initial_lattice(&cfg.robot)?;
        let agents = lattice.module_count() as u32;
        // Validate the policy set-up and the IGAPS schedule here, where the error is
        // easiest to read.
        agent::init::initial_policy(cfg)?;
        if cfg.reward.signal != shared::config::RewardSignal::Robot {
            anyhow::bail!(
                "run.toml field `reward.signal`: the swarm learns from the robot's reward (with \
                 or without a baseline); local rewards are a setting of the in-process engine \
                 (`coordinator train`, `coordinator experiment`)"
            );
        }
        if opts.checkpoints.resume && cfg.reward.baseline != 0.0 {
            anyhow::bail!(
                "--resume: a checkpoint does not hold the reward baseline's running mean \
                 (run.toml field `reward.baseline`); rerun from the start"
            );
        }
        if cfg.igaps.as_ref().is_some_and(|s| s.restart_temperature) {
            anyhow::bail!(
                "run.toml field `igaps.restart_temperature`: the swarm runs beta's schedule \
                 once over the run; restarting it per stage is a setting of the in-process \
                 engine (`coordinator train`, `coordinator experiment`)"
            );
        }
        let plan = if agent::learners::of(cfg.algorithm).staged() {
            Some(StagePlan::new(cfg, lattice)?)
        } else {
            None
        };
        let resumed = if opts.checkpoints.resume {
            let r = Resumed::load(dir)?;
            let modules = match &plan {
                Some(plan) => {
                    let (k, _) = plan
                        .resume_point(&r.rows)
                        .map_err(|e| anyhow::anyhow!("{}: {e}", r.name))?
                        .state_stage();
                    plan.size(k)
                }
                None => agents,
            };
            r.ck.expect_run(&cfg.to_toml(), modules, &r.name)?;
            Some(r)
        } else {
            dir.write("run.toml", cfg.to_toml().as_bytes())?;
            None
        };
        Ok(Prepared {
            agents,
            plan,
            resumed,
        })
    }
}

/// Runs `cfg` as a swarm of processes (the `world-server` and `agent` binaries beside
/// this coordinator) over iceoryx2; writes the same files as `coordinator train`, and
/// `logs/`.
pub(super) fn run_swarm_ipc(cfg: &RunConfig, dir: &RunDir, opts: &SwarmOptions) -> Result<Summary> {
    let placed = super::placement::resolve(opts.placement.as_ref(), cfg.execution)?;
    let prep = Prepared::new(cfg, dir, opts)?;
    let opts = &opts.for_agents(prep.agents);
    super::limits::check(prep.agents)?;
    let config_path = std::path::absolute(dir.path("run.toml")).context("resolving run.toml")?;
    let run_id = opts
        .run_id
        .clone()
        .unwrap_or_else(|| shared::transport::unique_run_id("swarm"));
    let layout: SwarmLayout = shared::messages::layout_for(&run_id, prep.agents, cfg);
    dir.write(
        learning::output::RUN_ID_FILE,
        format!("{run_id}\n").as_bytes(),
    )?;
    let me = std::env::current_exe()
        .map(|p| p.display().to_string())
        .unwrap_or_else(|_| "coordinator".into());
    eprintln!(
        "swarm run id {run_id}; watch it live from another terminal: {me} watch {}",
        dir.dir.display()
    );
    tracing::info!(cores = %placed.cores, "{}", placed.reason);
    eprintln!("swarm {}", placed.reason);
    // Stale files of a crashed earlier run under this id go first; a live one is refused.
    match transport_ipc::sweep::remove_if_unused(&run_id) {
        Ok(k) => tracing::debug!(removed = k, "stale files of the run id removed"),
        Err(shared::transport::TransportError::RunActive { alive }) => {
            anyhow::bail!(
                "run id {run_id} is in use by live processes ({alive:?}): choose another --run-id"
            )
        }
        Err(e) => tracing::warn!(error = %e, "cleanup of the run id's stale files failed"),
    }
    // No linger: the coordinator closes its endpoint only after every process of the run
    // is gone, so nobody is left to receive what it sent last (with the default it waited
    // a second for the confirmations of killed peers).
    // Outboxes opened at their first send: the agents are spawned after this, and each
    // fork would copy (and close at exec) the descriptors of an outbox to every agent.
    let ipc_options = IpcOptions {
        linger: Duration::ZERO,
        lazy_outboxes: true,
        ..IpcOptions::default()
    };
    let t: IpcTransport = IpcTransport::open(&layout, Peer::Coordinator, &ipc_options)
        .context("opening the coordinator's endpoint")?;
    let common = vec![
        "--run-id".to_string(),
        run_id.clone(),
        "--agents".into(),
        prep.agents.to_string(),
        "--config".into(),
        config_path.display().to_string(),
    ];
    let world = vec![
        "--turn-timeout-ms".into(),
        opts.agent_timeout.as_millis().to_string(),
        "--rounds".into(),
        opts.rounds.to_string(),
    ];
    // The placement holds once the start-up is over (`Nodes::place`, the coordinator
    // too): until then every process may use the coordinator's cores.
    let launch = Launch {
        faults: opts.misbehave.clone(),
        cores: placed.restricts().then(|| placed.cores.clone()),
        ..Launch::here(&dir.path("logs"), common, world)?
    };
    let result = ProcessNodes::new(launch).and_then(|nodes| drive(&prep, cfg, dir, opts, t, nodes));
    match ipc::remove_run_resources(&layout) {
        Ok(k) => tracing::debug!(removed = k, "the run's files removed"),
        Err(e) => tracing::warn!(error = %e, "could not remove the run's resources"),
    }
    result
}

/// Runs `cfg` as a swarm on the coordinator's endpoint `t` (opened as
/// [`Peer::Coordinator`] of the run's layout, `shared::messages::layout_for`), its nodes
/// run by `nodes`; writes the same files as [`run_swarm`] but `logs/`.
pub fn run_swarm_on<T: Transport, N: Nodes>(
    cfg: &RunConfig,
    dir: &RunDir,
    opts: &SwarmOptions,
    t: T,
    nodes: N,
) -> Result<Summary> {
    let prep = Prepared::new(cfg, dir, opts)?;
    let opts = &opts.for_agents(prep.agents);
    drive(&prep, cfg, dir, opts, t, nodes)
}

/// The run with its driver, then everyone stopped whatever happened.
fn drive<T: Transport, N: Nodes>(
    prep: &Prepared,
    cfg: &RunConfig,
    dir: &RunDir,
    opts: &SwarmOptions,
    t: T,
    nodes: N,
) -> Result<Summary> {
    let mut d = Driver::new(t, nodes, cfg, prep.agents, opts);
    let result = start_and_run(&mut d, prep, dir, opts);
    let living: Vec<Peer> = std::iter::once(Peer::World)
        .chain(d.living().map(Peer::Agent))
        .collect();
    d.nodes.release(&living);
    // Asked to stop: nobody is told (a thousand messages to processes about to be killed).
    if !d.interrupted {
        d.shutdown_all();
    } else {
        d.kill_all();
    }
    tracing::debug!("run over; stopping the nodes");
    if let Err(e) = d.traffic.write(dir) {
        tracing::warn!(error = %format!("{e:#}"), "messages.csv not written");
    }
    if d.refused > 0 {
        eprintln!(
            "coordinator: refused {} control messages (undecodable, or in another process's name)",
            d.refused
        );
    }
    if d.world_refused > 0 {
        eprintln!(
            "coordinator: the world-server refused {} requests over the run (see {})",
            d.world_refused,
            dir.path("logs/world.log").display()
        );
    }
    let Driver {
        t,
        nodes,
        interrupted,
        ..
    } = d;
    if interrupted {
        // Asked to stop: the nodes have nothing left to save (the run's state is in its
        // last checkpoint), so they were killed, all at once, rather than told (a
        // thousand agents closing their endpoints one after the other on a busy machine
        // took seconds); the endpoint closes while the kernel ends them.
        drop(t);
        tracing::debug!("endpoint closed");
        nodes.finish(Duration::ZERO);
    } else {
        nodes.finish(Duration::from_secs(5));
        drop(t);
    }
    tracing::debug!("nodes gone");
    result
}

/// Starts the nodes, puts the run where it stands (its stage, its checkpoint), then runs
/// the episodes.
fn start_and_run<T: Transport, N: Nodes>(
    d: &mut Driver<T, N>,
    prep: &Prepared,
    dir: &RunDir,
    opts: &SwarmOptions,
) -> Result<Summary> {
    let plan = prep.plan.as_ref();
    // Where the run starts: from scratch, or where the checkpoint says; IGAPS: in which
    // stage, and whether at its start (the checkpoint then holds the previous stage's
    // policies, which the new stage takes over).
    let resumed = prep.resumed.as_ref();
    let rows = resumed.map(|r| r.rows.clone()).unwrap_or_default();
    let (mut p, boundary) = Progress::of(plan, rows)?;
    bring_up(d, plan, p.stage, resumed.map(|r| &r.ck), boundary, "")?;
    if let Some(ck) = resumed.map(|r| &r.ck) {
        tracing::info!(episodes_done = ck.episodes_done, "resumed");
    }
    let label = format!("swarm {}", d.cfg.algorithm.name());
    let cfg = d.cfg.clone();
    let curve = open_curve(dir, resumed)?;
    run_loop(d, &cfg, plan, dir, &opts.checkpoints, &label, &mut p, curve)
}

/// Starts the world-server and an agent for every module of IGAPS stage `stage` (the
/// whole robot outside IGAPS) and puts them in the state of checkpoint `ck` (a resumed
/// run's, or the one a run rolls back to when its world-server died; none: a fresh
/// run). `boundary`: `ck` was taken at the end of the stage before `stage`, which begins
/// now from its policies. Modules inert at the checkpoint stay so (no agent, no restart),
/// unless a new stage begins. `label` tells the processes' logs from earlier ones.
pub(super) fn bring_up<T: Transport, N: Nodes>(
    d: &mut Driver<T, N>,
    plan: Option<&StagePlan>,
    stage: usize,
    ck: Option<&Checkpoint>,
    boundary: bool,
    label: &str,
) -> Result<()> {
    if let Some(plan) = plan {
        d.roster.n = plan.size(stage);
    }
    let agents = d.roster.agents as usize;
    d.roster.dead = vec![false; agents];
    d.roster.restarts = vec![0; agents];
    if let Some(ck) = ck.filter(|_| !boundary) {
        for (i, &k) in ck.restarts.iter().enumerate().take(d.roster.n as usize) {
            d.roster.restarts[i] = k;
        }
        for &i in &ck.inert {
            if i < d.roster.n {
                d.roster.dead[i as usize] = true;
                d.roster.restarts[i as usize] = d.opts.restart_budget;
            }
        }
    }
    d.nodes.start(Peer::World, label)?;
    let first: Vec<u32> = d.living().collect();
    for &i in &first {
        // A thousand spawns take seconds: a stop asked meanwhile is heard at once.
        if d.nodes.interrupt_requested() {
            d.interrupted = true;
            anyhow::bail!(super::inbox::Interrupted);
        }
        d.nodes.start(Peer::Agent(i), label)?;
    }
    d.register(true, &first, d.opts.start_timeout)?;
    let started: Vec<Peer> = std::iter::once(Peer::World)
        .chain(first.iter().map(|&i| Peer::Agent(i)))
        .collect();
    d.nodes.place(&started)?;
    if let Some(plan) = plan {
        let prev = match ck {
            Some(ck) if boundary => Some(ck.policies.clone()),
            _ => None,
        };
        d.set_up_stage(plan, stage, prev)?;
    }
    if let Some(ck) = ck {
        if !boundary {
            d.restore(ck)?;
        }
        d.last_checkpoint = Some(ck.clone());
    }
    Ok(())
}

impl<T: Transport, N: Nodes> Episodes for Driver<T, N> {
    fn episode(&mut self, e: u32, beta: f64) -> Result<(EpisodeResult, String)> {
        self.events.clear();
        let r = self.run_episode(e, beta)?;
        self.after_failures(beta)?;
        Ok((r, self.events.join(";")))
    }

    fn enter_stage(&mut self, plan: &StagePlan, k: usize, _used: u32, beta: f64) -> Result<()> {
        // A stage's engine starts its reward baseline from 0 (the reward's scale changes
        // with the robot's size): so does the swarm's.
        self.baseline = learning::reward::Baseline::new(self.cfg.reward.baseline, 1);
        let prev = self.stage_policies(beta)?;
        self.set_up_stage(plan, k, Some(prev))
    }

    fn interrupted(&mut self) -> bool {
        self.interrupted
    }

    fn checkpoint(&mut self, curve: CurveMark) -> Result<Option<Checkpoint>> {
        self.take_checkpoint(curve)
    }

    fn recover(
        &mut self,
        err: &anyhow::Error,
        plan: Option<&StagePlan>,
        p: &mut Progress,
    ) -> Result<Option<CurveMark>> {
        self.restart_world(err, plan, p)
    }

    fn save_policies(&mut self, dir: &RunDir, _rows: &[EpisodeResult]) -> Result<()> {
        let beta = self
            .cfg
            .beta
            .at(self.cfg.episodes.saturating_sub(1), self.cfg.episodes);
        self.write_policies(dir, beta)
    }
}
