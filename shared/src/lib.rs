//! Types every process of the system shares: actions, observations, configuration,
//! the policy file format, seeded random streams, the wire messages and the transport.
//!
//! The model these types implement is written out in `docs/MODEL.md` (lattice rules,
//! observations, execution, reward, learning), with every choice we made where the seeds
//! left one open.

pub mod action;
pub mod config;
pub mod cpus;
pub mod framed;
pub mod guard;
pub mod messages;
pub mod observation;
pub mod policy_file;
pub mod rng;
pub mod transport;

pub use action::{Action, ActionSet, Dir};

/// Logs of every binary of the system: to stderr, filtered by `RUST_LOG` (default
/// `warn`).
pub fn init_logging() {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "warn".into()),
        )
        .with_writer(std::io::stderr)
        .init();
}
pub use observation::ObservationModel;
