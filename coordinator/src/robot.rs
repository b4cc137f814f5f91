//! Building the initial lattice of a run (kept here for callers of `coordinator::robot`).

pub use world::format::{initial_lattice, RobotError};
