//! The transport options of the run's processes (`world-server serve`, `agent`): which
//! transport, and for Zenoh whom to connect to. The coordinator passes them to the
//! processes it starts; the Zenoh endpoint they describe is opened by the crate
//! `transport-zenoh` (`transport_zenoh::zenoh_options`), in a build with `zenoh`.

use super::TransportKind;
use std::path::PathBuf;

/// What a process built without Zenoh says to `--transport zenoh`.
pub const NO_ZENOH: &str = "this build has no Zenoh transport (the \
    default build is lean); build with it: `cargo build --release --workspace --features \
    zenoh` (README, \"Modules on several machines\")";

/// `--transport`, `--connect`, `--zenoh-config` of a process of the run.
#[derive(clap::Args, Debug, Clone, Default)]
pub struct TransportArgs {
    /// What the run's processes talk over: iceoryx2 (shared memory, one host) or zenoh
    /// (TCP or TLS, several hosts; a build with the `zenoh` feature).
    #[arg(long, default_value = "iceoryx2")]
    pub transport: TransportKind,
    /// Zenoh: the coordinator's endpoint (`tcp/HOST:PORT`, `tls/HOST:PORT`).
    #[arg(long, value_name = "ENDPOINT")]
    pub connect: Option<String>,
    /// Zenoh: a Zenoh configuration file (JSON5) to start from, e.g. TLS certificates.
    #[arg(long, value_name = "FILE")]
    pub zenoh_config: Option<PathBuf>,
}

impl TransportArgs {
    /// The arguments that give a child process these options.
    pub fn to_args(&self) -> Vec<String> {
        let mut out = vec!["--transport".to_string(), self.transport.name().to_string()];
        if let Some(c) = &self.connect {
            out.extend(["--connect".to_string(), c.clone()]);
        }
        if let Some(f) = &self.zenoh_config {
            out.extend(["--zenoh-config".to_string(), f.display().to_string()]);
        }
        out
    }
}
