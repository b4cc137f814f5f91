//! The coordinator: the in-process engine, experiments, and the supervisor of the swarm.

pub mod args;
pub mod checkpoint;
pub mod engine;
pub mod output;
pub mod robot;
pub mod swarm;
pub mod train;
pub mod igaps;
pub mod convergence;
pub mod experiment;
pub mod plot;
pub mod render;
