//! The coordinator: the in-process engine, experiments, and the supervisor of the swarm.

pub mod agreement;
pub mod args;
pub mod checkpoint;
pub mod checkpoint_writer;
pub mod clean;
pub mod convergence;
pub mod curve;
pub mod engine;
pub mod experiment;
pub mod igaps;
pub mod optimum;
pub mod output;
pub mod plot;
pub mod render;
pub mod reward;
pub mod run_lock;
pub mod run_loop;
pub mod swarm;
pub mod trace;
pub mod train;
pub mod watch;
