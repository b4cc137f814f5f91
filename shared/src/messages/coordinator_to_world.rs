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
    /// Checkpoint: send me your random generator's state (answer `Rng`).
    DumpRng,
    /// Resume: take this random generator state (answer `Rng` with it).
    RestoreRng { rng: Vec<u8> },
    /// Module `module`'s agent failed (`inert = true`): from now on (also mid-episode) the
    /// module is a passive block, it keeps its cell but gets no turns; or it is back.
    /// No answer.
    SetInert { module: u32, inert: bool },
    /// IGAPS: from now on the robot is stage `stage`'s: `modules` (module `i` at
    /// `modules[i]`, at most the swarm's size) on `obstacles`, and the world's generator
    /// is re-seeded with `seed` (`shared::rng::stream(seed, Stream::World)`); every module
    /// is active. Answer `StageReady` (or `Problem` for a robot that breaks the rules).
    Stage {
        stage: u32,
        seed: u64,
        modules: Vec<(i32, i32)>,
        obstacles: Vec<(i32, i32)>,
    },
}
