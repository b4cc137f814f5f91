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
    /// Synchronous, batched rounds (`world::server::RoundProtocol::Batched`): round `step`
    /// of (episode) begins and this is what you see now; answer with the action you would
    /// take (`AgentToWorld::Act`), drawn with a fresh uniform that you keep for the round.
    /// Unless a [`WorldToAgent::Recheck`] follows, it is the action of your turn.
    RoundStart {
        module: u32,
        episode: u32,
        step: u32,
        observation: u32,
        beta: f64,
    },
    /// Synchronous, batched rounds: before your turn in (episode, step) other modules
    /// moved and you now see `observation`; choose again with the uniform you drew at the
    /// round's start (`AgentToWorld::Rechosen`). The action counted is this one.
    Recheck {
        module: u32,
        episode: u32,
        step: u32,
        observation: u32,
    },
    /// Synchronous, planned rounds (`world::server::RoundProtocol::Plans`): from round
    /// `step` of (episode) on you see `observation`; answer with your actions for the
    /// rounds to come (`AgentToWorld::Plan`), each with its round's draw. The world takes
    /// round r's action at your turn in round r if you still see `observation` then, and
    /// asks again otherwise (or when the plan runs out).
    Look {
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
    /// Learning by agreement, at the episode's end: your eastward displacement over the
    /// episode and your living face neighbours (what a contact sensor tells), nothing more.
    Contact {
        module: u32,
        episode: u32,
        displacement: i64,
        neighbours: Neighbours,
    },
}

/// The face neighbours of a module on the square lattice: at most four ids (each below
/// [`crate::transport::MAX_AGENTS`], so 16 bits each on the wire), in increasing order.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Neighbours {
    len: u8,
    ids: [u32; 4],
}

impl Neighbours {
    /// At most four ids below 65535, in increasing order; `None` else.
    pub fn new(ids: &[u32]) -> Option<Neighbours> {
        if ids.len() > 4 || ids.iter().any(|&i| i >= 0xFFFF) || ids.windows(2).any(|w| w[0] >= w[1])
        {
            return None;
        }
        let mut n = Neighbours {
            len: ids.len() as u8,
            ids: [0; 4],
        };
        n.ids[..ids.len()].copy_from_slice(ids);
        Some(n)
    }

    pub fn as_slice(&self) -> &[u32] {
        &self.ids[..self.len as usize]
    }

    fn pack(&self) -> u64 {
        let mut b = u64::MAX;
        for (k, &id) in self.as_slice().iter().enumerate() {
            b &= !(0xFFFF << (16 * k));
            b |= u64::from(id) << (16 * k);
        }
        b
    }

    fn unpack(b: u64, len: u32) -> Option<Neighbours> {
        if len > 4 {
            return None;
        }
        let ids: Vec<u32> = (0..len)
            .map(|k| ((b >> (16 * k)) & 0xFFFF) as u32)
            .collect();
        Neighbours::new(&ids)
    }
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
            WorldToAgent::RoundStart {
                module,
                episode,
                step,
                observation,
                beta,
            } => frame(
                kind::ROUND_START,
                module,
                episode,
                step,
                u64::from(observation),
                beta.to_bits(),
            ),
            WorldToAgent::Look {
                module,
                episode,
                step,
                observation,
                beta,
            } => frame(
                kind::LOOK,
                module,
                episode,
                step,
                u64::from(observation),
                beta.to_bits(),
            ),
            WorldToAgent::Recheck {
                module,
                episode,
                step,
                observation,
            } => frame(
                kind::RECHECK,
                module,
                episode,
                step,
                u64::from(observation),
                0,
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
            WorldToAgent::Contact {
                module,
                episode,
                displacement,
                neighbours,
            } => frame(
                kind::CONTACT,
                module,
                episode,
                neighbours.len as u32,
                displacement as u64,
                neighbours.pack(),
            ),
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
            kind::ROUND_START => Ok(WorldToAgent::RoundStart {
                module: f.module,
                episode: f.episode,
                step: f.step,
                observation: obs()?,
                beta: f64::from_bits(f.b),
            }),
            kind::LOOK => Ok(WorldToAgent::Look {
                module: f.module,
                episode: f.episode,
                step: f.step,
                observation: obs()?,
                beta: f64::from_bits(f.b),
            }),
            kind::RECHECK => Ok(WorldToAgent::Recheck {
                module: f.module,
                episode: f.episode,
                step: f.step,
                observation: obs()?,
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
            kind::CONTACT => Ok(WorldToAgent::Contact {
                module: f.module,
                episode: f.episode,
                displacement: f.a as i64,
                neighbours: Neighbours::unpack(f.b, f.step)
                    .ok_or(DecodeError::OutOfRange("neighbours"))?,
            }),
            k => Err(DecodeError::UnknownKind(k)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_frames_round_trip() {
        for m in [
            WorldToAgent::RoundStart {
                module: 3,
                episode: 7,
                step: 49,
                observation: 255,
                beta: 0.25,
            },
            WorldToAgent::Recheck {
                module: 69,
                episode: 1,
                step: 0,
                observation: 17,
            },
            WorldToAgent::Look {
                module: 2,
                episode: 8,
                step: 20,
                observation: 3,
                beta: 1.5,
            },
        ] {
            assert_eq!(WorldToAgent::decode(&m.encode()), Ok(m));
        }
        let mut f = WorldToAgent::Recheck {
            module: 0,
            episode: 0,
            step: 0,
            observation: 1,
        }
        .encode();
        f.a = u64::MAX;
        assert!(WorldToAgent::decode(&f).is_err());
    }

    #[test]
    fn a_contact_frame_round_trips_and_bad_neighbours_are_refused() {
        for ids in [&[][..], &[3], &[0, 7, 4095], &[1, 2, 3, 4]] {
            let m = WorldToAgent::Contact {
                module: 9,
                episode: 4,
                displacement: -3,
                neighbours: Neighbours::new(ids).expect("valid"),
            };
            let back = WorldToAgent::decode(&m.encode()).expect("decodes");
            assert_eq!(back, m);
            let WorldToAgent::Contact { neighbours, .. } = back else {
                panic!("{back:?}")
            };
            assert_eq!(neighbours.as_slice(), ids);
        }
        assert!(Neighbours::new(&[4, 2]).is_none());
        assert!(Neighbours::new(&[1, 2, 3, 4, 5]).is_none());
        let mut f = WorldToAgent::Contact {
            module: 0,
            episode: 0,
            displacement: 1,
            neighbours: Neighbours::new(&[1, 2]).expect("valid"),
        }
        .encode();
        f.step = 5;
        assert!(WorldToAgent::decode(&f).is_err());
        f.step = 2;
        f.b = (1 << 16) | 5; // 5 then 1: not increasing
        assert!(WorldToAgent::decode(&f).is_err());
    }
}
