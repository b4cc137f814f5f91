//! Coordinator to world-server (control).

use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum CoordinatorToWorld {
    /// Answer to the world's `Hello`.
    Welcome,
    /// Reset the lattice to the initial configuration of `modules` modules (IGAPS stages
    /// change it) and run episode `episode` at temperature `beta`.
    RunEpisode {
        episode: u32,
        modules: u32,
        beta: f64,
    },
    /// Stop: the run is over (or aborted).
    Shutdown,
}
