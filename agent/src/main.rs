//! `agent`: one module of the swarm, in its own process. It knows its module id, its
//! configuration, its observations and its reward, nothing else: it holds its policy and
//! learner (the same code as the in-process engine). This binary parses its arguments,
//! opens the transport (iceoryx2, or Zenoh with `--transport zenoh` in a build with the
//! `zenoh` feature) and hands it to the protocol loop (`agent::node::Agent`).

use agent::cli::AgentArgs;
use agent::node::Agent;
use anyhow::{Context, Result};
use clap::Parser;
use shared::transport::{Peer, Transport, TransportArgs, TransportKind};
use std::time::Duration;
use transport_ipc::IpcTransport;

#[derive(Parser, Debug, Clone)]
#[command(
    name = "agent",
    version,
    about = "One learning module of the swarm (started by the coordinator)"
)]
struct Cli {
    #[command(flatten)]
    args: AgentArgs,
    #[command(flatten)]
    net: TransportArgs,
}

/// `agent --join ENDPOINT --token T --module I`: an agent on another host joins a run
/// whose coordinator listens at ENDPOINT (`coordinator swarm --transport zenoh
/// --remote-modules ...` prints the command). Everything else comes over the wire.
#[cfg(feature = "zenoh")]
#[derive(Parser, Debug, Clone)]
#[command(
    name = "agent",
    version,
    about = "One learning module that joins a run from another host"
)]
struct JoinCli {
    /// The coordinator's endpoint (`tcp/HOST:PORT`, `tls/HOST:PORT`).
    #[arg(long, value_name = "ENDPOINT")]
    join: String,
    /// The run's join token (the coordinator printed it).
    #[arg(long)]
    token: String,
    /// The module this agent runs.
    #[arg(long)]
    module: u32,
    /// The run to join (default: the one the coordinator at ENDPOINT runs).
    #[arg(long)]
    run_id: Option<String>,
    /// A Zenoh configuration file (JSON5), e.g. TLS certificates.
    #[arg(long, value_name = "FILE")]
    zenoh_config: Option<std::path::PathBuf>,
    /// How long to wait for the coordinator's answer (ms).
    #[arg(long, default_value_t = 30_000)]
    join_timeout_ms: u64,
    /// Exit when the coordinator or world-server has been gone this long (ms).
    #[arg(long, default_value_t = 5000)]
    orphan_timeout_ms: u64,
}

fn main() -> std::process::ExitCode {
    shared::init_logging();
    if std::env::args().any(|a| a == "--join" || a.starts_with("--join=")) {
        #[cfg(not(feature = "zenoh"))]
        {
            eprintln!("agent: error: --join: {}", shared::transport::NO_ZENOH);
            return std::process::ExitCode::FAILURE;
        }
        #[cfg(feature = "zenoh")]
        let cli = JoinCli::parse();
        #[cfg(feature = "zenoh")]
        return match join(&cli) {
            Ok(()) => std::process::ExitCode::SUCCESS,
            Err(e) => {
                eprintln!("agent {}: error: {e:#}", cli.module);
                std::process::ExitCode::FAILURE
            }
        };
    }
    let cli = Cli::parse();
    if let Err(e) = shared::guard::die_with_supervisor(shared::guard::AGENT_PARENT_DEATH_SIGNAL) {
        eprintln!("agent {}: error: {e}", cli.args.module);
        return std::process::ExitCode::FAILURE;
    }
    let parent = shared::guard::ParentWatch::this_process();
    let result = run(&cli.args, &cli.net);
    // The endpoint is closed: without a coordinator, the run's last process removes its
    // files.
    if cli.net.transport == TransportKind::Iceoryx2 {
        transport_ipc::sweep::leave_orphaned(&cli.args.run_id, &parent, Duration::ZERO);
    }
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("agent {}: error: {e:#}", cli.args.module);
            std::process::ExitCode::FAILURE
        }
    }
}

fn run(args: &AgentArgs, net: &TransportArgs) -> Result<()> {
    let s = args.load()?;
    let me = Peer::Agent(args.module);
    let what = "opening the agent's endpoint";
    match net.transport {
        TransportKind::Iceoryx2 => {
            let t: IpcTransport =
                IpcTransport::open(&s.layout, me, &transport_ipc::sweep::agent_ipc_options())
                    .context(what)?;
            run_on(t, s, args)
        }
        #[cfg(feature = "zenoh")]
        TransportKind::Zenoh => {
            let o = transport_zenoh::zenoh_options(net, &s.layout, me)?;
            let t = transport_zenoh::ZenohTransport::open(&s.layout, me, &o).context(what)?;
            run_on(t, s, args)
        }
        #[cfg(not(feature = "zenoh"))]
        TransportKind::Zenoh => anyhow::bail!("--transport zenoh: {}", shared::transport::NO_ZENOH),
    }
}

fn run_on<T: Transport>(t: T, s: agent::cli::AgentStart, args: &AgentArgs) -> Result<()> {
    Agent::new(t, s.cfg, args.module, s.policy, s.opts)
        .run()
        .with_context(|| format!("run {}", args.run_id))
}

/// This host's name, for the coordinator's log.
#[cfg(feature = "zenoh")]
fn host_name() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|h| h.trim().to_string())
        .unwrap_or_else(|_| "unknown-host".into())
}

/// Joins the run at `cli.join` and serves its module until the run ends.
#[cfg(feature = "zenoh")]
fn join(cli: &JoinCli) -> Result<()> {
    use agent::node::AgentOptions;
    use shared::config::RunConfig;
    use shared::policy_file::PolicyFile;
    use std::time::Duration;
    use transport_zenoh::{join, ZenohOptions, ZenohTransport};

    let req = join::JoinRequest {
        run_id: cli.run_id.clone(),
        token: cli.token.clone(),
        module: cli.module,
        host: host_name(),
    };
    let base = ZenohOptions {
        config_file: cli.zenoh_config.clone(),
        ..ZenohOptions::default()
    };
    let patience = Duration::from_millis(cli.join_timeout_ms);
    let offer = join::join(&cli.join, &req, &base, patience)
        .with_context(|| format!("joining the run at {}", cli.join))?;
    let cfg = RunConfig::from_toml(&offer.config, "the coordinator's run.toml")?;
    let layout = shared::messages::layout_for(&offer.run_id, offer.agents, &cfg);
    let name = "the coordinator's policy";
    let file = PolicyFile::from_bytes(&offer.policy, name)?;
    file.expect_shape(cfg.observation, cfg.actions.count() as u16, name)?;
    let policy = agent::AnyPolicy::from_file(&file, name)?;
    let me = Peer::Agent(cli.module);
    let listen = if transport_zenoh::listens(&layout, me) {
        vec![transport_zenoh::net::listen_towards(&cli.join)?]
    } else {
        Vec::new()
    };
    let o = ZenohOptions {
        connect: offer.connect.clone(),
        listen,
        epoch: Some(offer.epoch),
        lease: Duration::from_millis(offer.lease_ms),
        ..base
    };
    let t = ZenohTransport::open(&layout, me, &o).context("opening the agent's endpoint")?;
    eprintln!(
        "agent {}: joined run {} ({} agents) at {}",
        cli.module, offer.run_id, offer.agents, cli.join
    );
    let opts = AgentOptions {
        orphan_timeout: Duration::from_millis(cli.orphan_timeout_ms),
        ..AgentOptions::default()
    };
    Agent::new(t, cfg, cli.module, policy, opts)
        .with_stream(&offer.rng)
        .context("the coordinator's stream state is not one")?
        .run()
        .with_context(|| format!("run {}", offer.run_id))
}
