//! The coordinator: the in-process engine, experiments, and the supervisor of the swarm.

pub mod args;
pub mod engine;
pub mod output;
pub mod robot;
pub mod train;
