//! The world-server: owns the lattice of a swarm and arbitrates moves; `legal-moves`
//! prints the rules' verdict for a lattice file. `serve` parses its arguments, opens the
//! transport (iceoryx2, or Zenoh with `--transport zenoh` in a build with the `zenoh`
//! feature) and hands it to the protocol loop (`world::server::World`).

use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand};
use shared::config::RunConfig;
use shared::transport::{Peer, StateBroadcast, Transport, TransportArgs, TransportKind};
use std::path::PathBuf;
use std::time::Duration;
use transport_ipc::IpcTransport;
use world::server::{RoundProtocol, World, WorldOptions};

#[derive(Parser)]
#[command(
    name = "world-server",
    version,
    about = "The lattice world of a modular-robot swarm"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Print each module's legal actions: `x y A1 A2 ...` (among N NE E SE S SW W NW,
    /// NOP omitted), sorted by x then y.
    LegalMoves {
        /// A lattice file (`#` module, `X` obstacle, `.` empty; last line is y = 0).
        file: PathBuf,
    },
    /// Serve a swarm (started by the coordinator).
    Serve(ServeArgs),
}

#[derive(clap::Args, Debug, Clone)]
struct ServeArgs {
    /// The run's id: its iceoryx2 namespace.
    #[arg(long)]
    run_id: String,
    /// Number of agents in the swarm.
    #[arg(long)]
    agents: u32,
    /// The run's configuration (run.toml).
    #[arg(long)]
    config: PathBuf,
    /// Report an agent that has not answered its turn for this long (ms).
    #[arg(long, default_value_t = 5000)]
    turn_timeout_ms: u64,
    /// How far ahead synchronous rounds are planned: `plans` (each module's actions for
    /// the rounds to come under its view, asked again when its view changed) or `turns`
    /// (a horizon of one round: one look and one answer per module, in the round's
    /// order); the same curve.
    #[arg(long, value_enum, default_value_t = RoundProtocol::default())]
    rounds: RoundProtocol,
    #[command(flatten)]
    net: TransportArgs,
}

/// `world-server serve`: the run's world on the chosen transport.
fn serve(args: &ServeArgs) -> Result<()> {
    let cfg = RunConfig::load(&args.config)
        .with_context(|| format!("loading {}", args.config.display()))?;
    let layout = shared::messages::layout_for(&args.run_id, args.agents, &cfg);
    let what = "opening the world's endpoint";
    match args.net.transport {
        TransportKind::Iceoryx2 => {
            let t: IpcTransport = IpcTransport::open(
                &layout,
                Peer::World,
                &transport_ipc::sweep::child_ipc_options(),
            )
            .context(what)?;
            serve_on(t, cfg, args)
        }
        #[cfg(feature = "zenoh")]
        TransportKind::Zenoh => {
            let o = transport_zenoh::zenoh_options(&args.net, &layout, Peer::World)?;
            let t =
                transport_zenoh::ZenohTransport::open(&layout, Peer::World, &o).context(what)?;
            serve_on(t, cfg, args)
        }
        #[cfg(not(feature = "zenoh"))]
        TransportKind::Zenoh => bail!("--transport zenoh: {}", shared::transport::NO_ZENOH),
    }
}

fn serve_on<T: Transport + StateBroadcast>(t: T, cfg: RunConfig, args: &ServeArgs) -> Result<()> {
    let opts = WorldOptions {
        turn_timeout: Duration::from_millis(args.turn_timeout_ms),
        parent: shared::guard::ParentWatch::this_process(),
        rounds: args.rounds,
        ..WorldOptions::default()
    };
    let world = World::new(t, cfg, opts)?;
    if world.modules() != args.agents {
        bail!(
            "the configuration's robot has {} modules but --agents is {}",
            world.modules(),
            args.agents
        );
    }
    world
        .serve()
        .with_context(|| format!("run {}", args.run_id))
}

fn main() -> std::process::ExitCode {
    shared::init_logging();
    let cli = Cli::parse();
    match run(cli) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("world-server: error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Serve(args) => {
            shared::guard::die_with_supervisor(shared::guard::WORLD_PARENT_DEATH_SIGNAL)
                .context("asking for the parent-death signal")?;
            let parent = shared::guard::ParentWatch::this_process();
            let result = serve(&args);
            // The endpoint is closed: without a coordinator (it was killed: this process
            // got its parent-death signal), the world-server waits for the agents the
            // kernel is killing and removes the run's files.
            if args.net.transport == TransportKind::Iceoryx2 {
                transport_ipc::sweep::leave_orphaned(
                    &args.run_id,
                    &parent,
                    transport_ipc::sweep::ORPHAN_LEAVE_PATIENCE,
                );
            }
            result
        }
        Command::LegalMoves { file } => {
            let mut l = world::format::read_lattice(&file)
                .with_context(|| format!("reading lattice {}", file.display()))?;
            let mut ids: Vec<u32> = (0..l.module_count() as u32).collect();
            ids.sort_by_key(|&i| (l.position(i).x, l.position(i).y));
            let mut out = String::new();
            for id in ids {
                let p = l.position(id);
                out.push_str(&format!("{} {}", p.x, p.y));
                for a in l.legal_moves(id) {
                    out.push(' ');
                    out.push_str(a.name());
                }
                out.push('\n');
            }
            print!("{out}");
            Ok(())
        }
    }
}
