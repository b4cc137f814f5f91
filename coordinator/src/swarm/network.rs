//! `coordinator swarm`'s transport options: iceoryx2 (one host), or Zenoh (several hosts;
//! the run itself is [`super::zenoh`], in a build with the `zenoh` feature).

use anyhow::{bail, Result};
use shared::transport::TransportKind;
use std::path::PathBuf;
use std::time::Duration;

/// `coordinator swarm`'s transport options.
#[derive(clap::Args, Debug, Clone)]
pub struct NetworkArgs {
    /// What the run's processes talk over: iceoryx2 (shared memory, one host) or zenoh
    /// (TCP, or TLS with --zenoh-config; modules on several hosts).
    #[arg(long, default_value = "iceoryx2")]
    pub transport: TransportKind,
    /// Zenoh: where the coordinator listens (`tcp/ADDRESS:PORT`, port 0: any free one).
    /// Only the loopback unless another address is given here.
    #[arg(long, value_name = "ENDPOINT", default_value = "tcp/127.0.0.1:0")]
    pub listen: String,
    /// Zenoh: modules whose agents join from other hosts (`4,5`); the coordinator prints
    /// the command that starts each and waits for them.
    #[arg(long, value_delimiter = ',', value_name = "IDS")]
    pub remote_modules: Vec<u32>,
    /// Zenoh: how long to wait for a remote module's agent to join (at the start, and
    /// after its link dropped, with --on-agent-failure restart) (ms).
    #[arg(long, default_value_t = 120_000)]
    pub join_timeout_ms: u64,
    /// Zenoh: a Zenoh configuration file (JSON5) for every endpoint of the run, e.g. TLS
    /// certificates (README, "Modules on several machines").
    #[arg(long, value_name = "FILE")]
    pub zenoh_config: Option<PathBuf>,
}

/// A run over Zenoh (`SwarmOptions::network`).
#[derive(Clone, Debug)]
pub struct Network {
    pub listen: String,
    pub remote: Vec<u32>,
    pub join_timeout: Duration,
    pub zenoh_config: Option<PathBuf>,
}

impl NetworkArgs {
    /// The run's network, `None` for iceoryx2 (then no Zenoh option may be given).
    pub fn network(&self) -> Result<Option<Network>> {
        if self.transport == TransportKind::Iceoryx2 {
            if !self.remote_modules.is_empty() || self.zenoh_config.is_some() {
                bail!("--remote-modules and --zenoh-config need --transport zenoh");
            }
            return Ok(None);
        }
        check_listen(&self.listen)?;
        Ok(Some(Network {
            listen: self.listen.clone(),
            remote: self.remote_modules.clone(),
            join_timeout: Duration::from_millis(self.join_timeout_ms),
            zenoh_config: self.zenoh_config.clone(),
        }))
    }
}

/// Whether `--listen` names an endpoint Zenoh can listen on.
#[cfg(feature = "zenoh")]
fn check_listen(listen: &str) -> Result<()> {
    use anyhow::Context;
    transport_zenoh::net::parse(listen).with_context(|| format!("--listen {listen}"))?;
    Ok(())
}

/// A build without Zenoh refuses `--transport zenoh`.
#[cfg(not(feature = "zenoh"))]
fn check_listen(_: &str) -> Result<()> {
    bail!("--transport zenoh: {}", shared::transport::NO_ZENOH)
}
