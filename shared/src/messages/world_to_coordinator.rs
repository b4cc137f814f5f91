//! World-server to coordinator (control).

use serde::{Deserialize, Serialize};

/// What an episode did, as the world-server saw it (its reward: `world::episode::reward`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct EpisodeDone {
    pub episode: u32,
    pub modules: u32,
    pub sum_x_start: i64,
    pub sum_x_end: i64,
    /// Actions that moved a module.
    pub moves: u64,
    /// Move actions that failed.
    pub failed: u64,
    /// Action requests answered.
    pub requests: u64,
    /// Requests and messages the world refused so far in the run (wrong sender, wrong
    /// turn, out of range, undecodable).
    pub refused: u64,
    /// Synchronous: the looks the world sent agents (`Look`; with a horizon of one round,
    /// one a turn).
    pub turn_frames: u64,
    /// Synchronous: the looks at a module whose plan still covered the round (its view
    /// had changed).
    pub rechecks: u64,
    /// Planned rounds with tables: the modules the world tells what they played
    /// (`Played`, sent right after this report), in increasing order. Their agents, if
    /// they learn pooled, send their counters on it, without an `EpisodeEnd`.
    pub played: Vec<u32>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum WorldToCoordinator {
    /// The world-server is up.
    Hello { pid: u32, modules: u32 },
    /// An episode ended.
    EpisodeDone(EpisodeDone),
    /// The world-server refused something (a bad request from an agent) or failed.
    Problem { message: String },
    /// My random generator's state (answer to `DumpRng` and `RestoreRng`).
    Rng { rng: Vec<u8> },
    /// Agent `module` did not answer its turn in time; I now treat it as inert.
    AgentSilent { module: u32, episode: u32 },
    /// Agent `module`'s endpoint was gone when I sent it a message of episode `episode`
    /// (its process ended, or its link dropped); I now treat it as inert. The
    /// coordinator may hear of the death later from its own watch: this tells it before
    /// the episode's accounting does.
    AgentGone { module: u32, episode: u32 },
    /// The robot of IGAPS stage `stage` (of `modules` modules) is in place.
    StageReady { stage: u32, modules: u32 },
}
