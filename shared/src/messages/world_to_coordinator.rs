//! World-server to coordinator (control).

use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum WorldToCoordinator {
    /// The world-server is up.
    Hello { pid: u32, modules: u32 },
    /// An episode ended; the reward is `(sum_x_end - sum_x_start) / modules`.
    EpisodeDone {
        episode: u32,
        modules: u32,
        sum_x_start: i64,
        sum_x_end: i64,
        moves: u64,
        failed: u64,
        requests: u64,
        /// Requests and messages the world refused so far in the run (wrong sender,
        /// wrong turn, out of range, undecodable).
        refused: u64,
    },
    /// The world-server refused something (a bad request from an agent) or failed.
    Problem { message: String },
    /// My random generator's state (answer to `DumpRng` and `RestoreRng`).
    Rng { rng: Vec<u8> },
    /// Agent `module` did not answer its turn in time; I now treat it as inert.
    AgentSilent { module: u32, episode: u32 },
    /// The robot of IGAPS stage `stage` (of `modules` modules) is in place.
    StageReady { stage: u32, modules: u32 },
}
