//! `coordinator`: runs learning in-process, supervises the swarm, runs experiments.

use anyhow::Result;
use clap::{Parser, Subcommand};
use coordinator::args::RunArgs;
use coordinator::output::RunDir;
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

#[derive(Subcommand)]
enum Command {
    /// Learn in-process (all modules in this process): fast, for many runs.
    Train {
        #[command(flatten)]
        run: RunArgs,
        /// Output directory: curve.csv, timings.csv, policy.bin, run.toml.
        #[arg(long, default_value = "runs/train")]
        out: PathBuf,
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
    },
    /// Reproduce one of the seeds' experiments: parallel runs, CSVs and PNG plots.
    Experiment(coordinator::experiment::ExperimentArgs),
    /// Draw an episode of a saved policy: a strip of frames (.png) or an animation (.gif).
    Render(coordinator::render::RenderArgs),
}

fn main() -> std::process::ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "warn".into()),
        )
        .with_writer(std::io::stderr)
        .init();
    match run(Cli::parse()) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("coordinator: error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Swarm { run, out, run_id } => {
            let cfg = run.to_config()?;
            let dir = RunDir::create(&out)?;
            let opts = coordinator::swarm::SwarmOptions {
                run_id,
                ..Default::default()
            };
            let summary = coordinator::swarm::run_swarm(&cfg, &dir, &opts)?;
            summary.print(&format!(
                "swarm {} ({} agent processes)",
                cfg.algorithm.name(),
                world::format::initial_lattice(&cfg.robot)?.module_count()
            ));
            println!("  outputs in {}", out.display());
            Ok(())
        }
        Command::Train { run, out } => {
            let cfg = run.to_config()?;
            let dir = RunDir::create(&out)?;
            let summary = coordinator::train::train(&cfg, &dir)?;
            summary.print(&format!(
                "train {} ({} modules)",
                cfg.algorithm.name(),
                world::format::initial_lattice(&cfg.robot)?.module_count()
            ));
            println!("  outputs in {}", out.display());
            Ok(())
        }
        Command::Experiment(args) => coordinator::experiment::run(args),
        Command::Render(args) => coordinator::render::run(args),
    }
}
