//! World-server to agent (hot path).

use super::{frame, kind, DecodeError};
use crate::transport::HotFrame;

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum WorldToAgent {
    /// Synchronous: it is your turn in (episode, step); this is what you see; act at
    /// temperature `beta` (the episode's, from the coordinator's schedule).
    YourTurn {
        module: u32,
        episode: u32,
        step: u32,
        observation: u32,
        beta: f64,
    },
    /// Asynchronous: episode `episode` starts; take `steps` actions on your own clock at
    /// temperature `beta`.
    Start {
        module: u32,
        episode: u32,
        steps: u32,
        beta: f64,
    },
    /// Asynchronous: your observation as of the moment the request arrived.
    Observation {
        module: u32,
        episode: u32,
        seq: u32,
        observation: u32,
        beta: f64,
    },
    /// Asynchronous: your action was applied; `moved` says whether it executed.
    ActResult {
        module: u32,
        episode: u32,
        seq: u32,
        moved: bool,
    },
}

impl WorldToAgent {
    pub fn encode(&self) -> HotFrame {
        match *self {
            WorldToAgent::YourTurn {
                module,
                episode,
                step,
                observation,
                beta,
            } => frame(
                kind::YOUR_TURN,
                module,
                episode,
                step,
                u64::from(observation),
                beta.to_bits(),
            ),
            WorldToAgent::Observation {
                module,
                episode,
                seq,
                observation,
                beta,
            } => frame(
                kind::OBSERVATION,
                module,
                episode,
                seq,
                u64::from(observation),
                beta.to_bits(),
            ),
            WorldToAgent::ActResult {
                module,
                episode,
                seq,
                moved,
            } => frame(kind::ACT_RESULT, module, episode, seq, u64::from(moved), 0),
            WorldToAgent::Start {
                module,
                episode,
                steps,
                beta,
            } => frame(kind::START, module, episode, steps, 0, beta.to_bits()),
        }
    }

    pub fn decode(f: &HotFrame) -> Result<WorldToAgent, DecodeError> {
        let obs = || u32::try_from(f.a).map_err(|_| DecodeError::OutOfRange("observation"));
        match f.kind {
            kind::YOUR_TURN => Ok(WorldToAgent::YourTurn {
                module: f.module,
                episode: f.episode,
                step: f.step,
                observation: obs()?,
                beta: f64::from_bits(f.b),
            }),
            kind::OBSERVATION => Ok(WorldToAgent::Observation {
                module: f.module,
                episode: f.episode,
                seq: f.step,
                observation: obs()?,
                beta: f64::from_bits(f.b),
            }),
            kind::START => Ok(WorldToAgent::Start {
                module: f.module,
                episode: f.episode,
                steps: f.step,
                beta: f64::from_bits(f.b),
            }),
            kind::ACT_RESULT => Ok(WorldToAgent::ActResult {
                module: f.module,
                episode: f.episode,
                seq: f.step,
                moved: f.a == 1,
            }),
            k => Err(DecodeError::UnknownKind(k)),
        }
    }
}
