//! The swarm's messages, one module per direction.
//!
//! Hot-path messages (a look, a plan, an asynchronous request) are fixed-size [`HotFrame`]s sent zero-copy;
//! control messages (episode ends, counters, registration) are serde enums encoded with
//! bincode 2 behind a one-byte direction tag and the protocol version, so a receiver
//! refuses a message meant for someone else or from a build that speaks another protocol.

pub mod agent_to_agent;
pub mod agent_to_coordinator;
pub mod agent_to_world;
pub mod coordinator_to_agent;
pub mod coordinator_to_world;
pub mod world_to_agent;
pub mod world_to_coordinator;

use crate::transport::HotFrame;
use serde::{de::DeserializeOwned, Serialize};

/// Version of the swarm protocol; processes of different versions refuse each other.
pub const PROTOCOL_VERSION: u16 = 9;

/// The direction tags of control messages.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
pub enum Direction {
    AgentToCoordinator = 1,
    CoordinatorToAgent = 2,
    CoordinatorToWorld = 3,
    WorldToCoordinator = 4,
    /// Learning by agreement, between face neighbours.
    AgentToAgent = 5,
    /// Synchronous rounds: an agent's table of plans, one per view
    /// ([`agent_to_world::Table`]).
    AgentToWorld = 6,
    /// Synchronous rounds with tables: the views a module played, from the world at the
    /// episode's end ([`world_to_agent::Played`]).
    WorldToAgent = 7,
}

/// A message that cannot be decoded.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum DecodeError {
    #[error("empty control message")]
    Empty,
    #[error("control message for direction {found}, expected {expected}")]
    WrongDirection { found: u8, expected: u8 },
    #[error("peer speaks protocol version {found}, this build speaks {PROTOCOL_VERSION}")]
    Version { found: u16 },
    #[error("control message does not decode: {0}")]
    Body(String),
    #[error("hot frame of unknown kind {0}")]
    UnknownKind(u32),
    #[error("hot frame field out of range: {0}")]
    OutOfRange(&'static str),
}

/// Encodes a control message of direction `dir`.
pub fn encode<T: Serialize>(dir: Direction, msg: &T) -> Vec<u8> {
    let mut out = vec![dir as u8];
    out.extend_from_slice(&PROTOCOL_VERSION.to_le_bytes());
    // Encoding our own enums into a Vec cannot fail.
    if let Ok(body) = bincode::serde::encode_to_vec(msg, bincode::config::standard()) {
        out.extend_from_slice(&body);
    }
    out
}

/// The direction tag of a control message, if any.
pub fn direction_of(bytes: &[u8]) -> Option<u8> {
    bytes.first().copied()
}

/// Decodes a control message of direction `dir`; refuses any other direction, another
/// protocol version, trailing bytes or a damaged body.
pub fn decode<T: DeserializeOwned>(dir: Direction, bytes: &[u8]) -> Result<T, DecodeError> {
    let (&tag, rest) = bytes.split_first().ok_or(DecodeError::Empty)?;
    if tag != dir as u8 {
        return Err(DecodeError::WrongDirection {
            found: tag,
            expected: dir as u8,
        });
    }
    if rest.len() < 2 {
        return Err(DecodeError::Body("no version".into()));
    }
    let version = u16::from_le_bytes([rest[0], rest[1]]);
    if version != PROTOCOL_VERSION {
        return Err(DecodeError::Version { found: version });
    }
    let body = &rest[2..];
    let cfg = bincode::config::standard().with_limit::<{ 64 << 20 }>();
    let (msg, used) = bincode::serde::decode_from_slice(body, cfg)
        .map_err(|e| DecodeError::Body(e.to_string()))?;
    if used != body.len() {
        return Err(DecodeError::Body(format!(
            "{} trailing bytes",
            body.len() - used
        )));
    }
    Ok(msg)
}

/// A hot frame's kind tags.
pub mod kind {
    /// Agent to world (asynchronous): apply my action now.
    pub const ACT: u32 = 2;
    /// World to agent (asynchronous): your observation, as of now.
    pub const OBSERVATION: u32 = 3;
    /// Agent to world (asynchronous): I want to observe.
    pub const OBSERVE: u32 = 4;
    /// World to agent (asynchronous): your action was applied (a = 1 if it moved).
    pub const ACT_RESULT: u32 = 5;
    /// World to agent (asynchronous): the episode starts; act on your own clock.
    pub const START: u32 = 6;
    /// World to agent (learning by agreement, at an episode's end): your own eastward
    /// displacement and your living face neighbours.
    pub const CONTACT: u32 = 7;
    /// World to agent (synchronous): plan your actions from round `step` on, as long as
    /// you see this (`a`: the observation in the low 32 bits, the horizon in the next 16,
    /// whether a table may answer in bit 48).
    pub const LOOK: u32 = 10;
    /// Agent to world (synchronous): my actions from round `step` on, for as long as I
    /// see what you told me.
    pub const PLAN: u32 = 11;
}

/// Synchronous rounds: the rounds one `Plan` frame covers at most (4 bits an action: 16 in the
/// frame's `a`, 14 in `b` below the count).
pub const PLAN_ROUNDS: u32 = 30;

/// Synchronous rounds: the rounds one [`agent_to_world::Table`] covers at most.
pub const TABLE_ROUNDS: u32 = 100;

/// Synchronous rounds: the actions one [`agent_to_world::Table`] holds at most (its views times
/// its rounds); an agent that knows more views sends the ones it saw most often.
pub const TABLE_MAX_ACTIONS: usize = 16 * 1024;

/// A view-report entry for a round in which the module had no turn (it was inert).
pub const NO_TURN: u16 = u16::MAX;

pub(crate) fn frame(kind: u32, module: u32, episode: u32, step: u32, a: u64, b: u64) -> HotFrame {
    HotFrame {
        kind,
        module,
        episode,
        step,
        a,
        b,
    }
}

/// The swarm layout of run `run_id` of `cfg` with `modules` agents. Every process of the
/// run computes it the same way (the transport's settings must be identical everywhere).
/// The largest control message is a pooled counter sum (at most one row per observation,
/// each row 1 + actions varints of at most 5 bytes) or a handed-over policy (at most one
/// f64 per table entry).
pub fn layout_for(
    run_id: &str,
    modules: u32,
    cfg: &crate::config::RunConfig,
) -> crate::transport::SwarmLayout {
    let observations = cfg.observation.count();
    let actions = cfg.actions.count();
    let rows = observations.min(modules as usize * cfg.steps as usize);
    let counts = rows * 5 * (actions + 1);
    let policy = observations * actions * 9;
    // An agreement message: at most every observation's row, 5 bytes of varint and one
    // f64 per action each.
    let agree = observations * (5 + 8 * actions);
    // Planned rounds: an agent's table (one byte an action, three of varint a view) and
    // the world's report of a module's view at every round (three bytes each).
    let table = TABLE_MAX_ACTIONS + 3 * observations.min(TABLE_MAX_ACTIONS);
    let views = 3 * cfg.steps as usize;
    let largest = counts.max(policy).max(agree).max(table).max(views);
    let layout = crate::transport::SwarmLayout::new(run_id, modules, 4096 + largest);
    if cfg.learning == crate::config::Learning::Agreement {
        layout.with_routes(crate::transport::Routes::Mesh)
    } else {
        layout
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn wrong_direction_and_version_are_refused() {
        let b = encode(Direction::AgentToCoordinator, &7u32);
        assert_eq!(decode::<u32>(Direction::AgentToCoordinator, &b), Ok(7));
        assert!(matches!(
            decode::<u32>(Direction::CoordinatorToAgent, &b),
            Err(DecodeError::WrongDirection { .. })
        ));
        let mut v = b.clone();
        v[1] = 99;
        assert!(matches!(
            decode::<u32>(Direction::AgentToCoordinator, &v),
            Err(DecodeError::Version { .. })
        ));
        assert_eq!(
            decode::<u32>(Direction::AgentToCoordinator, &[]),
            Err(DecodeError::Empty)
        );
        let mut t = b;
        t.push(0);
        assert!(matches!(
            decode::<u32>(Direction::AgentToCoordinator, &t),
            Err(DecodeError::Body(_))
        ));
    }

    proptest! {
        #[test]
        fn decoders_never_panic_on_garbage(bytes in prop::collection::vec(any::<u8>(), 0..200)) {
            let _ = decode::<agent_to_coordinator::AgentToCoordinator>(Direction::AgentToCoordinator, &bytes);
            let _ = decode::<coordinator_to_agent::CoordinatorToAgent>(Direction::CoordinatorToAgent, &bytes);
            let _ = decode::<coordinator_to_world::CoordinatorToWorld>(Direction::CoordinatorToWorld, &bytes);
            let _ = decode::<world_to_coordinator::WorldToCoordinator>(Direction::WorldToCoordinator, &bytes);
            let _ = decode::<agent_to_agent::AgentToAgent>(Direction::AgentToAgent, &bytes);
            let _ = decode::<agent_to_world::Table>(Direction::AgentToWorld, &bytes);
        }

        #[test]
        fn hot_decoders_never_panic(kind in 0u32..13, module: u32, episode: u32, step: u32, a: u64, b: u64) {
            let f = frame(kind, module, episode, step, a, b);
            let _ = agent_to_world::AgentToWorld::decode(&f, 9);
            let _ = world_to_agent::WorldToAgent::decode(&f);
        }
    }
}
