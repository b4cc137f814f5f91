//! Agent to world-server (hot path).

use super::{frame, kind, DecodeError};
use crate::transport::HotFrame;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum AgentToWorld {
    /// Synchronous: the action for the turn (episode, step) the world granted.
    Act {
        module: u32,
        episode: u32,
        step: u32,
        action: u8,
    },
    /// Synchronous, batched rounds: the action chosen again for the turn (episode, step)
    /// after a `Recheck` (the uniform of the round's start, the new observation).
    Rechosen {
        module: u32,
        episode: u32,
        step: u32,
        action: u8,
    },
    /// Asynchronous: send me my observation now (`seq` counts the module's requests).
    Observe { module: u32, episode: u32, seq: u32 },
    /// Asynchronous: apply this action now (`seq` as in the matching `Observe`).
    ActAsync {
        module: u32,
        episode: u32,
        seq: u32,
        action: u8,
    },
}

impl AgentToWorld {
    pub fn encode(&self) -> HotFrame {
        match *self {
            AgentToWorld::Act {
                module,
                episode,
                step,
                action,
            } => frame(kind::ACT, module, episode, step, u64::from(action), 0),
            AgentToWorld::Rechosen {
                module,
                episode,
                step,
                action,
            } => frame(kind::ACT, module, episode, step, u64::from(action), 2),
            AgentToWorld::Observe {
                module,
                episode,
                seq,
            } => frame(kind::OBSERVE, module, episode, seq, 0, 0),
            AgentToWorld::ActAsync {
                module,
                episode,
                seq,
                action,
            } => frame(kind::ACT, module, episode, seq, u64::from(action), 1),
        }
    }

    /// Decodes a frame; `actions` is the number of actions of the run.
    pub fn decode(f: &HotFrame, actions: usize) -> Result<AgentToWorld, DecodeError> {
        match f.kind {
            kind::ACT => {
                if f.a >= actions as u64 {
                    return Err(DecodeError::OutOfRange("action"));
                }
                let action = f.a as u8;
                Ok(match f.b {
                    0 => AgentToWorld::Act {
                        module: f.module,
                        episode: f.episode,
                        step: f.step,
                        action,
                    },
                    1 => AgentToWorld::ActAsync {
                        module: f.module,
                        episode: f.episode,
                        seq: f.step,
                        action,
                    },
                    2 => AgentToWorld::Rechosen {
                        module: f.module,
                        episode: f.episode,
                        step: f.step,
                        action,
                    },
                    _ => return Err(DecodeError::OutOfRange("act mode")),
                })
            }
            kind::OBSERVE => Ok(AgentToWorld::Observe {
                module: f.module,
                episode: f.episode,
                seq: f.step,
            }),
            k => Err(DecodeError::UnknownKind(k)),
        }
    }

    pub fn module(&self) -> u32 {
        match *self {
            AgentToWorld::Act { module, .. }
            | AgentToWorld::Rechosen { module, .. }
            | AgentToWorld::Observe { module, .. }
            | AgentToWorld::ActAsync { module, .. } => module,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_range() {
        for m in [
            AgentToWorld::Act {
                module: 3,
                episode: 9,
                step: 49,
                action: 8,
            },
            AgentToWorld::Observe {
                module: 1,
                episode: 2,
                seq: 3,
            },
            AgentToWorld::ActAsync {
                module: 1,
                episode: 2,
                seq: 3,
                action: 0,
            },
            AgentToWorld::Rechosen {
                module: 5,
                episode: 6,
                step: 7,
                action: 4,
            },
        ] {
            assert_eq!(AgentToWorld::decode(&m.encode(), 9), Ok(m));
        }
        let bad = AgentToWorld::Act {
            module: 0,
            episode: 0,
            step: 0,
            action: 9,
        }
        .encode();
        assert_eq!(
            AgentToWorld::decode(&bad, 9),
            Err(DecodeError::OutOfRange("action"))
        );
    }
}
