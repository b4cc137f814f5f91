//! Agent to world-server: the hot path's frames, and planned rounds' [`Table`] (control).

use super::{frame, kind, DecodeError, PLAN_ROUNDS};
use crate::transport::HotFrame;
use serde::{Deserialize, Serialize};

/// Planned rounds: a module's plans for every view in `views`, from round `from` on, sent
/// as the answer to a `Look` (control: it is larger than a hot frame). The plan of
/// `views[i]` is `actions[i * rounds .. (i + 1) * rounds]`, its action of round `from + k`
/// at index `k`, each drawn with its round's uniform. `views` is strictly increasing and
/// holds the looked-at view; the world takes a plan at any of the module's turns the table
/// covers while the module sees that plan's view, and reports each turn's view at the
/// episode's end (so the agent counts what was played).
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Table {
    pub module: u32,
    pub episode: u32,
    pub from: u32,
    pub rounds: u32,
    pub views: Vec<u16>,
    /// Serde bytes (bincode: the length, then one copy) rather than a sequence of single
    /// bytes, each its own call: a table holds thousands of actions.
    #[serde(with = "serde_bytes")]
    pub actions: Vec<u8>,
}

/// What is wrong with a table's shape ([`Table::validate`]).
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum TableError {
    #[error("views not strictly increasing")]
    ViewsOutOfOrder,
    #[error("a view beyond the {observations} observations")]
    ViewOutOfRange { observations: usize },
    #[error("{actions} actions for {views} views of {rounds} rounds")]
    Shape {
        actions: usize,
        views: usize,
        rounds: u32,
    },
    #[error("an action beyond the {action_count} actions")]
    ActionOutOfRange { action_count: usize },
}

impl Table {
    /// Checks the table's shape: `rounds` rounds, increasing views below `observations`,
    /// as many actions as views times rounds, each below `action_count`.
    pub fn validate(&self, observations: usize, action_count: usize) -> Result<(), TableError> {
        if self.views.windows(2).any(|w| w[0] >= w[1]) {
            return Err(TableError::ViewsOutOfOrder);
        }
        if self
            .views
            .last()
            .is_some_and(|&v| usize::from(v) >= observations)
        {
            return Err(TableError::ViewOutOfRange { observations });
        }
        if self.actions.len() != self.views.len() * self.rounds as usize {
            return Err(TableError::Shape {
                actions: self.actions.len(),
                views: self.views.len(),
                rounds: self.rounds,
            });
        }
        if self.actions.iter().any(|&a| usize::from(a) >= action_count) {
            return Err(TableError::ActionOutOfRange { action_count });
        }
        Ok(())
    }

    /// The plan of view `v`, if the table has one.
    pub fn plan_of(&self, v: u16) -> Option<&[u8]> {
        let i = self.views.binary_search(&v).ok()?;
        let r = self.rounds as usize;
        self.actions.get(i * r..(i + 1) * r)
    }
}

/// A module's actions for the rounds to come (planned rounds): at most [`PLAN_ROUNDS`],
/// each below 16.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Plan {
    len: u8,
    actions: [u8; PLAN_ROUNDS as usize],
}

impl Plan {
    /// At most [`PLAN_ROUNDS`] actions, each below 16; `None` else.
    pub fn new(actions: &[u8]) -> Option<Plan> {
        if actions.len() > PLAN_ROUNDS as usize || actions.iter().any(|&a| a >= 16) {
            return None;
        }
        let mut p = Plan {
            len: actions.len() as u8,
            actions: [0; PLAN_ROUNDS as usize],
        };
        p.actions[..actions.len()].copy_from_slice(actions);
        Some(p)
    }

    pub fn as_slice(&self) -> &[u8] {
        &self.actions[..self.len as usize]
    }

    /// 16 actions in `a`, 14 in the low 56 bits of `b`, the length in its top byte.
    fn pack(&self) -> (u64, u64) {
        let (mut a, mut b) = (0u64, u64::from(self.len) << 56);
        for (k, &x) in self.as_slice().iter().enumerate() {
            if k < 16 {
                a |= u64::from(x) << (4 * k);
            } else {
                b |= u64::from(x) << (4 * (k - 16));
            }
        }
        (a, b)
    }

    fn unpack(a: u64, b: u64) -> Option<Plan> {
        let len = (b >> 56) as usize;
        if len > PLAN_ROUNDS as usize {
            return None;
        }
        let actions: Vec<u8> = (0..len)
            .map(|k| {
                let w = if k < 16 {
                    a >> (4 * k)
                } else {
                    b >> (4 * (k - 16))
                };
                (w & 0xF) as u8
            })
            .collect();
        Plan::new(&actions)
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum AgentToWorld {
    /// Synchronous: my actions from round `step` of (episode) on, the answer to a `Look`
    /// (one action, with a horizon of one round).
    Plan {
        module: u32,
        episode: u32,
        step: u32,
        plan: Plan,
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
            AgentToWorld::Plan {
                module,
                episode,
                step,
                plan,
            } => {
                let (a, b) = plan.pack();
                frame(kind::PLAN, module, episode, step, a, b)
            }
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
            } => frame(kind::ACT, module, episode, seq, u64::from(action), 0),
        }
    }

    /// Decodes a frame; `actions` is the number of actions of the run.
    pub fn decode(f: &HotFrame, actions: usize) -> Result<AgentToWorld, DecodeError> {
        match f.kind {
            kind::ACT => {
                if f.a >= actions as u64 {
                    return Err(DecodeError::OutOfRange("action"));
                }
                if f.b != 0 {
                    return Err(DecodeError::OutOfRange("act"));
                }
                Ok(AgentToWorld::ActAsync {
                    module: f.module,
                    episode: f.episode,
                    seq: f.step,
                    action: f.a as u8,
                })
            }
            kind::PLAN => {
                let plan = Plan::unpack(f.a, f.b).ok_or(DecodeError::OutOfRange("plan"))?;
                if plan.as_slice().iter().any(|&a| usize::from(a) >= actions) {
                    return Err(DecodeError::OutOfRange("action"));
                }
                Ok(AgentToWorld::Plan {
                    module: f.module,
                    episode: f.episode,
                    step: f.step,
                    plan,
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
            AgentToWorld::Plan { module, .. }
            | AgentToWorld::Observe { module, .. }
            | AgentToWorld::ActAsync { module, .. } => module,
        }
    }
}

#[cfg(test)]
mod table_tests {
    use super::*;
    use crate::messages::{decode, encode, Direction};

    fn table() -> Table {
        Table {
            module: 3,
            episode: 7,
            from: 10,
            rounds: 2,
            views: vec![4, 9, 200],
            actions: vec![0, 1, 2, 3, 8, 0],
        }
    }

    #[test]
    fn a_table_round_trips_and_finds_its_plans() {
        let t = table();
        let back: Table = decode(
            Direction::AgentToWorld,
            &encode(Direction::AgentToWorld, &t),
        )
        .expect("decodes");
        assert_eq!(back, t);
        assert_eq!(t.validate(256, 9), Ok(()));
        assert_eq!(t.plan_of(9), Some(&[2, 3][..]));
        assert_eq!(t.plan_of(200), Some(&[8, 0][..]));
        assert_eq!(t.plan_of(5), None);
    }

    #[test]
    fn a_misshapen_table_is_refused() {
        let mut t = table();
        t.views = vec![9, 4, 200];
        assert!(t.validate(256, 9).is_err(), "views out of order");
        let mut t = table();
        t.views = vec![4, 9, 256];
        assert!(t.validate(256, 9).is_err(), "view out of range");
        let mut t = table();
        t.actions.pop();
        assert!(t.validate(256, 9).is_err(), "too few actions");
        let mut t = table();
        t.actions[4] = 9;
        assert!(t.validate(256, 9).is_err(), "action out of range");
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_range() {
        for m in [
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
            AgentToWorld::Plan {
                module: 4,
                episode: 1,
                step: 20,
                plan: Plan::new(&[
                    8, 0, 3, 1, 2, 4, 5, 6, 7, 8, 8, 8, 8, 8, 8, 8, 1, 2, 3, 4, 5, 6, 7, 8, 0, 1,
                    2, 3, 4, 5,
                ])
                .expect("a plan"),
            },
            AgentToWorld::Plan {
                module: 4,
                episode: 1,
                step: 49,
                plan: Plan::new(&[2]).expect("a plan"),
            },
        ] {
            assert_eq!(AgentToWorld::decode(&m.encode(), 9), Ok(m));
        }
        let mut bad = AgentToWorld::ActAsync {
            module: 0,
            episode: 0,
            seq: 0,
            action: 9,
        }
        .encode();
        assert_eq!(
            AgentToWorld::decode(&bad, 9),
            Err(DecodeError::OutOfRange("action"))
        );
        bad.a = 0;
        bad.b = 2;
        assert_eq!(
            AgentToWorld::decode(&bad, 9),
            Err(DecodeError::OutOfRange("act"))
        );
        let mut plan = AgentToWorld::Plan {
            module: 0,
            episode: 0,
            step: 0,
            plan: Plan::new(&[8, 9]).expect("a plan"),
        }
        .encode();
        assert_eq!(
            AgentToWorld::decode(&plan, 9),
            Err(DecodeError::OutOfRange("action"))
        );
        plan.b = 31 << 56;
        assert_eq!(
            AgentToWorld::decode(&plan, 11),
            Err(DecodeError::OutOfRange("plan"))
        );
        assert!(Plan::new(&[16]).is_none());
        assert!(Plan::new(&[0; 31]).is_none());
    }
}
