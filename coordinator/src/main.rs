//! `coordinator`: runs learning in-process, supervises the swarm, runs experiments.

use anyhow::Result;
use clap::{Parser, Subcommand};
use coordinator::args::RunArgs;
use coordinator::output::RunDir;
use std::path::PathBuf;

#[derive(Parser)]
#[command(name = "coordinator", version, about = "Distributed reinforcement learning for self-reconfiguring modular robots")]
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
}

fn main() -> std::process::ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "warn".into()))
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
        Command::Train { run, out } => {
            let cfg = run.to_config()?;
            let dir = RunDir::create(&out)?;
            let summary = coordinator::train::train(&cfg, &dir)?;
            summary.print(&format!("train {} ({} modules)", cfg.algorithm.name(), coordinator::robot::initial_lattice(&cfg.robot)?.module_count()));
            println!("  outputs in {}", out.display());
            Ok(())
        }
    }
}
