//! `fault-agent`: the tests' faulty peer. The real agent loop (`agent::node::Agent`) on the
//! iceoryx2 transport wrapped to misbehave as `--fault SPEC` says (see
//! `integration_tests::fault`); `coordinator swarm --agent-misbehave MODULE=SPEC` starts
//! it for that module's first process. A bad spec is refused before anything starts.

use agent::cli::AgentArgs;
use agent::node::Agent;
use anyhow::{Context, Result};
use clap::Parser;
use integration_tests::fault::{Fault, FaultyTransport, Host};
use shared::transport::Peer;
use transport_ipc::IpcTransport;

#[derive(Parser, Debug, Clone)]
#[command(
    name = "fault-agent",
    about = "An agent that misbehaves as asked (tests only)"
)]
struct Cli {
    #[command(flatten)]
    args: AgentArgs,
    /// The fault (crash-at:K, hang-at:K, garbage, claim-id:J, claim-id-late:J, flood:K,
    /// forge-ctrl:J, forge-counts:J, old-protocol, none).
    #[arg(long)]
    fault: String,
}

fn main() -> std::process::ExitCode {
    shared::init_logging();
    let cli = Cli::parse();
    if let Err(e) = shared::guard::die_with_supervisor(shared::guard::AGENT_PARENT_DEATH_SIGNAL) {
        eprintln!("fault-agent {}: error: {e}", cli.args.module);
        return std::process::ExitCode::FAILURE;
    }
    let parent = shared::guard::ParentWatch::this_process();
    let result = run(&cli);
    // The endpoint is closed: without a coordinator, the run's last process removes its
    // files.
    transport_ipc::sweep::leave_orphaned(&cli.args.run_id, &parent, std::time::Duration::ZERO);
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("fault-agent {}: error: {e:#}", cli.args.module);
            std::process::ExitCode::FAILURE
        }
    }
}

fn run(cli: &Cli) -> Result<()> {
    let fault: Fault = cli
        .fault
        .parse()
        .with_context(|| format!("--fault {}", cli.fault))?;
    let args = &cli.args;
    let s = args.load()?;
    let t: IpcTransport = IpcTransport::open(
        &s.layout,
        Peer::Agent(args.module),
        &transport_ipc::sweep::agent_ipc_options(),
    )
    .context("opening the agent's endpoint")?;
    let t = FaultyTransport::new(t, fault, args.agents, Host::Process);
    Agent::new(t, s.cfg, args.module, s.policy, s.opts)
        .run()
        .with_context(|| format!("run {}", args.run_id))
}
