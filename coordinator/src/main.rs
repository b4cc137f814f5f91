//! `coordinator`: runs learning in-process, supervises the swarm, runs experiments.

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use learning::args::RunArgs;
use learning::run_lock::{self, Claim, Intent};
use learning::train::CheckpointOptions;
use std::path::PathBuf;

#[derive(Parser)]
#[command(
    name = "coordinator",
    version,
    about = "Distributed reinforcement learning for self-reconfiguring modular robots"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

/// Checkpoints and resuming.
#[derive(clap::Args, Clone, Debug)]
struct CheckpointArgs {
    /// Write checkpoint.bin (policies, generator states, curve) every K episodes, and
    /// at the end or a clean stop (Ctrl-C); 0: only then.
    #[arg(long, default_value_t = 100, value_name = "K")]
    checkpoint_every: u32,
    /// The shortest time between two checkpoints written to disk (ms): one taken sooner
    /// is written in its turn unless a newer one overtakes it. For tests (0: every one).
    #[arg(long, default_value_t = 1000, value_name = "MS", hide = true)]
    checkpoint_min_interval_ms: u64,
    /// Continue the run in DIR from its checkpoint.bin (its run.toml is the
    /// configuration; the run options and --out are not used).
    #[arg(long, value_name = "DIR")]
    resume: Option<PathBuf>,
    /// Stop cleanly after episode K (counted from the run's start), with a checkpoint,
    /// to continue later with --resume: a long run in chunks.
    #[arg(long, value_name = "K")]
    stop_after: Option<u32>,
    /// Replace the run that --out holds (its files are removed first); without it a
    /// fresh run refuses a directory that holds one.
    #[arg(long, conflicts_with = "resume")]
    force: bool,
}

impl CheckpointArgs {
    /// The run's configuration, its output directory claimed for the run's life (see
    /// `learning::run_lock`) and the checkpoint options. A run to resume that was
    /// killed before its first checkpoint starts again from its first episode.
    fn resolve(
        &self,
        run: &RunArgs,
        out: PathBuf,
    ) -> Result<(shared::config::RunConfig, Claim, CheckpointOptions)> {
        let mut opts = CheckpointOptions {
            every: self.checkpoint_every,
            resume: self.resume.is_some(),
            stop_after: self.stop_after,
            min_interval: std::time::Duration::from_millis(self.checkpoint_min_interval_ms),
        };
        match &self.resume {
            Some(dir) => {
                let claim = run_lock::claim(dir, Intent::Resume)?;
                let p = dir.join("run.toml");
                let cfg = shared::config::RunConfig::load(&p)
                    .with_context(|| format!("--resume: loading {}", p.display()))?;
                if !dir.join(learning::checkpoint::FILE_NAME).exists() {
                    tracing::warn!(
                        "--resume: {} has no checkpoint yet; the run starts from its first episode",
                        dir.display()
                    );
                    opts.resume = false;
                }
                Ok((cfg, claim, opts))
            }
            None => {
                let cfg = run.to_config()?;
                let claim = run_lock::claim(&out, Intent::Fresh { force: self.force })?;
                Ok((cfg, claim, opts))
            }
        }
    }
}

#[derive(Subcommand)]
enum Command {
    /// Learn in-process (all modules in this process): fast, for many runs.
    Train {
        #[command(flatten)]
        run: RunArgs,
        /// Output directory: curve.csv, timings.csv, policy.bin, run.toml.
        #[arg(long, default_value = "runs/train")]
        out: PathBuf,
        #[command(flatten)]
        ck: CheckpointArgs,
    },
    /// Learn with the distributed swarm: a world-server process and one agent process
    /// per module, talking over iceoryx2 shared memory (the same results as `train` for
    /// the same seed in synchronous mode).
    Swarm {
        #[command(flatten)]
        run: RunArgs,
        /// Output directory: curve.csv, timings.csv, policy.bin, run.toml, logs/.
        #[arg(long, default_value = "runs/swarm")]
        out: PathBuf,
        /// The run's iceoryx2 namespace (default: a fresh unique id).
        #[arg(long)]
        run_id: Option<String>,
        #[command(flatten)]
        ck: CheckpointArgs,
        /// What to do when an agent process dies or falls silent: leave its module in
        /// the lattice as a passive block, start a new agent for it, or stop the run.
        #[arg(long, value_enum, default_value = "restart")]
        on_agent_failure: coordinator::swarm::OnAgentFailure,
        /// How many times a module's agent may be restarted over the run.
        #[arg(long, default_value_t = 3)]
        restart_budget: u32,
        /// How many times the world-server may die and be restarted over the run: every
        /// process of the run is then started again from the last checkpoint, the curve
        /// cut back to it, and the run goes on (the same curve as without the failure);
        /// 0: the run stops, to be continued with --resume.
        #[arg(long, default_value_t = 3, value_name = "N")]
        world_restarts: u32,
        /// An agent silent this long while it owes a message counts as failed (ms).
        #[arg(long, default_value_t = 2000)]
        agent_timeout_ms: u64,
        /// Test-only fault injection: MODULE=SPEC starts that module's first agent as the
        /// tests' faulty peer `fault-agent --fault SPEC` (crash-at:K, hang-at:K, garbage,
        /// claim-id:J, ...; the list: tests/support/fault.rs).
        #[arg(long, hide = true, value_name = "MODULE=SPEC")]
        agent_misbehave: Vec<String>,
        #[command(flatten)]
        net: coordinator::swarm::network::NetworkArgs,
        /// Where the world-server and the agents run: `one-core` (the default of a
        /// synchronous run: its turns run one at a time, and a wake-up on the same core
        /// costs far less than one across cores), `spread` (the default of an
        /// asynchronous run: every core this process may use) or a list of cores (`1`,
        /// `0,2-3`).
        #[arg(long, value_name = "one-core|spread|LIST")]
        placement: Option<coordinator::swarm::placement::Placement>,
        /// How far ahead the world-server has synchronous rounds planned: `plans` (the
        /// default: each agent sends its actions for the rounds to come under what its
        /// module sees, and is asked again only when that view changed) or `turns` (a
        /// horizon of one round: each module's turn is one message to its agent and one
        /// answer, in the round's order); the same curve either way (BENCHMARKS.md).
        #[arg(long, value_enum, default_value_t = world::server::RoundProtocol::default())]
        rounds: world::server::RoundProtocol,
    },
    /// Reproduce one of the seeds' experiments: parallel runs, CSVs and PNG plots.
    Experiment(experiments::experiment::ExperimentArgs),
    /// Draw an episode of a saved policy: a strip of frames (.png) or an animation (.gif).
    Render(experiments::render::RenderArgs),
    /// Watch a running swarm's robot in the terminal, live (from another terminal).
    Watch(coordinator::watch::WatchArgs),
    /// Remove the shared-memory files of runs whose processes are all gone (every
    /// coordinator start does this too); a live run's files are never touched.
    Clean(coordinator::clean::CleanArgs),
}

fn main() -> std::process::ExitCode {
    shared::init_logging();
    match run(Cli::parse()) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("coordinator: error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli) -> Result<()> {
    if !matches!(cli.command, Command::Clean(_)) {
        coordinator::clean::sweep_at_start();
    }
    match cli.command {
        Command::Swarm {
            run,
            out,
            run_id,
            ck,
            on_agent_failure,
            restart_budget,
            world_restarts,
            agent_timeout_ms,
            agent_misbehave,
            net,
            placement,
            rounds,
        } => {
            let mut misbehave = Vec::new();
            for m in &agent_misbehave {
                let (id, how) = m
                    .split_once('=')
                    .with_context(|| format!("--agent-misbehave {m}: expected MODULE=SPEC"))?;
                let id: u32 = id
                    .parse()
                    .with_context(|| format!("--agent-misbehave {m}: bad module id"))?;
                misbehave.push((id, how.to_string()));
            }
            let (cfg, claim, checkpoints) = ck.resolve(&run, out)?;
            if cfg.igaps.as_ref().is_some_and(|s| s.carry != 1.0) {
                anyhow::bail!("--igaps-carry: the swarm carries every parameter over (1); a share is for `train` and the experiments");
            }
            let dir = &claim.dir;
            let opts = coordinator::swarm::SwarmOptions {
                run_id,
                checkpoints,
                on_agent_failure,
                restart_budget,
                world_restarts,
                agent_timeout: std::time::Duration::from_millis(agent_timeout_ms),
                misbehave,
                network: net.network()?,
                placement,
                rounds,
                ..Default::default()
            };
            let summary = coordinator::swarm::run_swarm(&cfg, dir, &opts)?;
            summary.print(&format!(
                "swarm {} ({} agent processes)",
                agent::learners::of(cfg.algorithm).label(),
                world::format::initial_lattice(&cfg.robot)?.module_count()
            ));
            println!("  outputs in {}", dir.dir.display());
            Ok(())
        }
        Command::Train { run, out, ck } => {
            let (cfg, claim, checkpoints) = ck.resolve(&run, out)?;
            let dir = &claim.dir;
            let summary = learning::train::train_with(&cfg, dir, &checkpoints)?;
            summary.print(&format!(
                "train {} ({} modules)",
                agent::learners::of(cfg.algorithm).label(),
                world::format::initial_lattice(&cfg.robot)?.module_count()
            ));
            println!("  outputs in {}", dir.dir.display());
            Ok(())
        }
        Command::Experiment(args) => experiments::experiment::run(args),
        Command::Render(args) => experiments::render::run(args),
        Command::Watch(args) => coordinator::watch::run(args),
        Command::Clean(args) => coordinator::clean::run(args),
    }
}
