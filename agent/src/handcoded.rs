//! The hand-coded eastward locomotion policy: a deterministic table over observations.
//!
//! Design (in the spirit of the caterpillar-tread rules of the sliding-cube literature):
//! modules circulate clockwise over the robot's top, from its back (West) to its front
//! (East), so the centre of mass moves East. Each rule looks only at the 8 neighbours;
//! "solid" is a module or an obstacle (a wall or pivot that a move may use). First match:
//!
//! 1. **Roll down the front**: E empty, S solid, SE empty: `SE` (over the pivot below).
//! 2. **Run along the top**: E empty, S and SE solid: `E` (slide along the top surface).
//! 3. **Climb the back**: W empty, N empty, E solid, NE empty: `NE` (over the pivot at E).
//! 4. **Go up the back**: W empty, N empty, E and NE solid: `N` (slide up the back wall).
//! 5. Otherwise `NOP`.
//!
//! Its mean reward is measured by `coordinator train --algorithm handcoded` and reported in
//! docs/RESULTS.md.

use crate::policy::FixedPolicy;
use shared::observation::{decode, Seen};
use shared::{Action, Dir, ObservationModel};

/// The rule's action for one neighbourhood.
pub fn rule(cells: &[Seen; 8]) -> Action {
    let solid = |d: Dir| cells[d.index()] != Seen::Empty;
    let empty = |d: Dir| cells[d.index()] == Seen::Empty;
    use Dir::*;
    let top = empty(N);
    if top && empty(E) && solid(S) && empty(SE) {
        Action::Move(SE)
    } else if top && empty(E) && solid(S) && solid(SE) {
        Action::Move(E)
    } else if empty(E) && empty(S) && solid(W) && solid(SW) {
        Action::Move(S)
    } else if top && empty(W) && empty(S) && empty(SW) && empty(NW) && solid(E) && empty(NE) {
        Action::Move(NE)
    } else {
        Action::Nop
    }
}

/// The hand-coded policy for a Moore observation model.
pub fn policy(observation: ObservationModel) -> FixedPolicy {
    let choice = (0..observation.count() as u32)
        .map(|o| rule(&decode(observation, o)).index() as u8)
        .collect();
    FixedPolicy::new(observation, Action::COUNT, choice)
}

/// The hand-coded policy as a run's learner: a fixed policy, it does not learn.
pub struct Handcoded;

impl crate::learners::kind::LearnerKind for Handcoded {
    fn label(&self) -> &'static str {
        "hand-coded"
    }

    fn initial_policy(
        &self,
        cfg: &shared::config::RunConfig,
    ) -> Result<crate::AnyPolicy, crate::learners::kind::InitError> {
        if cfg.observation == ObservationModel::VonNeumann {
            return Err(crate::learners::kind::InitError::HandcodedNeedsMoore);
        }
        Ok(crate::AnyPolicy::Fixed(policy(cfg.observation)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::policy::Policy;

    #[test]
    fn a_corner_module_rolls_and_a_lone_module_waits() {
        let p = policy(ObservationModel::Moore2);
        // Top-right corner of a block: W, SW, S are modules.
        let o = 1 << 6 | 1 << 5 | 1 << 4;
        assert_eq!(p.choice[o], Action::Move(Dir::SE).index() as u8);
        assert_eq!(p.choice[0], Action::Nop.index() as u8);
        let mut pi = vec![0.0; 9];
        p.probabilities(o as u32, 1.0, &mut pi);
        assert_eq!(pi[Action::Move(Dir::SE).index()], 1.0);
    }
}
