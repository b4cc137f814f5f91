//! Coordinator to agent (control).

use serde::{Deserialize, Serialize};

/// Counters in canonical sparse form, as `agent::SparseCounts` holds them.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct WireCounts {
    pub actions: u32,
    pub obs: Vec<u32>,
    pub counts: Vec<u32>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum CoordinatorToAgent {
    /// Answer to the agent's `Hello`.
    Welcome,
    /// The episode ended with this reward. Independent learners update from their own
    /// counters and answer `Updated`; pooled learners answer `Counts` (those the world
    /// told what they played, `Played`, answered it so and hear no `EpisodeEnd`). An
    /// independent agent that answered a look with a table counts its turns from the
    /// world's `Played` first.
    EpisodeEnd { episode: u32, reward: f64 },
    /// Pooled learning: the sum of every module's counters; apply the update with it.
    PooledUpdate {
        episode: u32,
        reward: f64,
        counts: WireCounts,
    },
    /// Write your policy to this file (atomically) and answer `Saved`.
    SavePolicy {
        path: String,
        beta: f64,
        note: String,
    },
    /// Stop.
    Shutdown,
    /// Checkpoint: send me your learner's state after `episode` episodes (answer `State`).
    DumpState { episode: u32 },
    /// Resume or restart: take this policy (policy file bytes) and random generator
    /// state (`shared::rng::save_state`) as yours (answer `Restored`).
    RestoreState { policy: Vec<u8>, rng: Vec<u8> },
    /// Heartbeat: answer `Pong` with the same `nonce` (at any time, also mid-episode).
    Ping { nonce: u64 },
}
