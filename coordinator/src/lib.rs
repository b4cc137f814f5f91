//! The coordinator: the swarm's driver and supervisor (`swarm`), `watch` and `clean`. The
//! in-process learning and the run loop are the crate `learning`, the experiments the crate
//! `experiments`; the binary (`main.rs`) parses the command line and calls them.

pub mod clean;
pub mod swarm;
pub mod watch;
