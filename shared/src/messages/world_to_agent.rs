//! World-server to agent: the hot path's frames, and planned rounds' [`Played`] (control).

use super::{frame, kind, DecodeError, PLAN_ROUNDS};
use crate::transport::HotFrame;
use serde::{Deserialize, Serialize};

/// Planned rounds with tables, at the episode's end: the view module `module` had at each
/// round of `episode` as the world played it (`messages::NO_TURN` where it had no turn).
/// Sent to every living module the world asked for a table in the episode, right after
/// the world's `EpisodeDone` (which lists them); the agent counts its turns from it
/// (control: it is as long as the episode). A pooled learner then sends its counters at
/// once (the episode's end for it); an independent one waits for the coordinator's
/// `EpisodeEnd` and its reward too, whichever comes first.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Played {
    pub module: u32,
    pub episode: u32,
    pub views: Vec<u16>,
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum WorldToAgent {
    /// Synchronous (`world::server` module docs): from round `step` of (episode) on you
    /// see `observation`; answer with your actions for the rounds to come at temperature
    /// `beta` (the episode's, from the coordinator's schedule), each drawn with its round's
    /// uniform: a `Plan` (`AgentToWorld::Plan`) of `horizon` rounds or as many as are left,
    /// or, if `tables`, a `Table` of every view you know. The world takes round r's
    /// action at your turn in round r if you still see that view then, and looks again
    /// otherwise (or when the plan runs out). A horizon of one round is a turn.
    Look {
        module: u32,
        episode: u32,
        step: u32,
        observation: u32,
        beta: f64,
        /// The most rounds a plan may cover: 1 to [`super::PLAN_ROUNDS`].
        horizon: u32,
        /// Whether a table may answer.
        tables: bool,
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
            WorldToAgent::Look {
                module,
                episode,
                step,
                observation,
                beta,
                horizon,
                tables,
            } => frame(
                kind::LOOK,
                module,
                episode,
                step,
                u64::from(observation) | (u64::from(horizon) << 32) | (u64::from(tables) << 48),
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
            kind::LOOK => {
                let horizon = ((f.a >> 32) & 0xFFFF) as u32;
                if f.a >> 49 != 0 || !(1..=PLAN_ROUNDS).contains(&horizon) {
                    return Err(DecodeError::OutOfRange("look"));
                }
                Ok(WorldToAgent::Look {
                    module: f.module,
                    episode: f.episode,
                    step: f.step,
                    observation: f.a as u32,
                    beta: f64::from_bits(f.b),
                    horizon,
                    tables: (f.a >> 48) == 1,
                })
            }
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
    fn a_look_round_trips_and_a_bad_horizon_is_refused() {
        let look = |horizon, tables| WorldToAgent::Look {
            module: 2,
            episode: 8,
            step: 20,
            observation: 255,
            beta: 1.5,
            horizon,
            tables,
        };
        for m in [look(1, false), look(PLAN_ROUNDS, true), look(7, false)] {
            assert_eq!(WorldToAgent::decode(&m.encode()), Ok(m));
        }
        for horizon in [0, PLAN_ROUNDS + 1] {
            assert!(WorldToAgent::decode(&look(horizon, false).encode()).is_err());
        }
        let mut f = look(1, true).encode();
        f.a |= 1 << 49;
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
