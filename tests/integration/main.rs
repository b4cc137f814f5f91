//! The integration tests: one binary (as in ripgrep) whose modules spawn the real
//! `coordinator`, `world-server` and `agent` binaries.

mod agreement;
mod cli;
mod committed;
mod crash;
mod experiment;
mod placement;
mod protocol;
mod reliability;
mod rounds;
mod scale;
mod stages;
mod swarm;
#[cfg(feature = "zenoh")]
mod zenoh;
