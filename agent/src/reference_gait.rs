//! The reference gait at scale (issue 24): the fastest eastward gait we found that a
//! module can play from its own observation alone, as the learners' policies do, so that
//! a learner's speed as a share of it means something.
//!
//! Two kinds of policy, both deterministic tables over the 256 Moore-2 observations:
//!
//! - **The two-lane tread** ([`two_lane_rule`], designed): the hand-coded policy
//!   (`handcoded.rs`) moves modules over the robot's top only; the lattice has no gravity,
//!   so the bottom is a lane as good as the top. This rule plays the hand-coded rules and,
//!   where none applies, their mirror image (North and South exchanged): modules run East
//!   along the top and along the bottom and roll over the front corners.
//! - **Learned tables** (in [`SEARCHED`], `learned-N`, at 6, 10, 20, 35 and 70 modules):
//!   the most probable action of each observation under a policy that GAPS with a reward
//!   baseline learned at that size (`coordinator experiment remedies`); the fastest
//!   candidates at 10 modules and above.
//! - **Searched tables** ([`SEARCHED`], at 6, 20, 70 and 200 modules): the tables found by a coordinate ascent over
//!   the 256 entries (`coordinator/examples/reference_gait.rs`, `search`), each at one
//!   robot size, on search seeds that are never used to measure. A search changes one
//!   observation's action at a time and keeps the change when the mean reward rises.
//!
//! [`for_modules`] is the reference at a size: the table that measured fastest there
//! (docs/RESULTS.md, "The reference gait at scale", and
//! `docs/results/reference-gait/summary.csv`). A learner's policy could be any of these
//! tables (each is a function of the module's observation), so a learner's reward as a
//! share of the reference is a share of what a policy of its kind can do; the reference
//! is the fastest we found, not a proven optimum.

use crate::policy::FixedPolicy;
use shared::observation::{decode, Seen};
use shared::{Action, Dir, ObservationModel};

/// North and South exchanged: the mirror image of a neighbourhood, or of an action.
fn mirror_dir(d: Dir) -> Dir {
    use Dir::*;
    match d {
        N => S,
        S => N,
        NE => SE,
        SE => NE,
        NW => SW,
        SW => NW,
        other => other,
    }
}

/// The two-lane tread's action for one neighbourhood: the hand-coded rule, else the
/// hand-coded rule of the mirrored neighbourhood, mirrored back.
pub fn two_lane_rule(cells: &[Seen; 8]) -> Action {
    let top = crate::handcoded::rule(cells);
    if top != Action::Nop {
        return top;
    }
    let mut m = [Seen::Empty; 8];
    for d in Dir::ALL {
        m[mirror_dir(d).index()] = cells[d.index()];
    }
    match crate::handcoded::rule(&m) {
        Action::Move(d) => Action::Move(mirror_dir(d)),
        a => a,
    }
}

/// The two-lane tread's choice for every Moore-2 observation.
pub fn two_lane() -> Vec<u8> {
    (0..256u32)
        .map(|o| two_lane_rule(&decode(ObservationModel::Moore2, o)).index() as u8)
        .collect()
}

/// The corner direction between two face directions (`N` and `E`: `NE`).
fn corner(a: Dir, b: Dir) -> Dir {
    use Dir::*;
    match (a, b) {
        (N, E) | (E, N) => NE,
        (S, E) | (E, S) => SE,
        (S, W) | (W, S) => SW,
        _ => NW,
    }
}

/// Whether `action` can be legal for a module seeing `cells`, by the lattice's local
/// rules (docs/MODEL.md, section 2): the target empty, a slide along a two-cell wall, a
/// convex move around exactly one pivot. The connectivity rule needs more than the
/// observation and may still refuse the move. `NOP` is always possible.
pub fn locally_possible(cells: &[Seen; 8], action: Action) -> bool {
    use Dir::*;
    let solid = |d: Dir| cells[d.index()] != Seen::Empty;
    let Action::Move(d) = action else {
        return true;
    };
    if solid(d) {
        return false;
    }
    match d {
        N | S | E | W => {
            let (a, b) = if matches!(d, N | S) { (W, E) } else { (N, S) };
            [a, b].into_iter().any(|s| solid(s) && solid(corner(d, s)))
        }
        _ => {
            let (u, v) = match d {
                NE => (N, E),
                SE => (S, E),
                SW => (S, W),
                _ => (N, W),
            };
            solid(u) != solid(v)
        }
    }
}

/// A searched table: the robot size it was searched at, the command, and its 256
/// action indices (0-8: N NE E SE S SW W NW NOP).
pub struct Searched {
    pub name: &'static str,
    pub modules: u32,
    pub command: &'static str,
    pub table: [u8; 256],
}

include!("reference_gait_tables.rs");

/// The reference gait's table for a robot of `n` modules: of the measured candidates, the
/// one fastest at the measured size nearest to `n` (docs/RESULTS.md).
pub fn for_modules(n: u32) -> Vec<u8> {
    let pick = REFERENCE_BY_SIZE
        .iter()
        .min_by_key(|(m, _)| m.abs_diff(n))
        .map_or("two-lane", |(_, name)| *name);
    by_name(pick).unwrap_or_else(two_lane)
}

/// A candidate by name: `hand-coded`, `two-lane`, or a searched table's name.
pub fn by_name(name: &str) -> Option<Vec<u8>> {
    match name {
        "hand-coded" => Some(crate::handcoded::policy(ObservationModel::Moore2).choice),
        "two-lane" => Some(two_lane()),
        _ => SEARCHED
            .iter()
            .find(|s| s.name == name)
            .map(|s| s.table.to_vec()),
    }
}

/// The reference gait for `n` modules as a deterministic policy.
pub fn policy(n: u32) -> FixedPolicy {
    FixedPolicy::new(ObservationModel::Moore2, Action::COUNT, for_modules(n))
}

/// The reference gait as a run's learner (`--algorithm reference`): the table of
/// [`for_modules`] at the run's robot size, a fixed policy that does not learn.
pub struct Reference;

impl crate::learners::kind::LearnerKind for Reference {
    fn label(&self) -> &'static str {
        "reference gait"
    }

    fn initial_policy(
        &self,
        cfg: &shared::config::RunConfig,
    ) -> Result<crate::AnyPolicy, crate::learners::kind::InitError> {
        use crate::learners::kind::InitError;
        if cfg.observation != ObservationModel::Moore2 {
            return Err(InitError::ReferenceNeedsMoore2 {
                field: "observation",
            });
        }
        if cfg.actions.count() != Action::COUNT {
            return Err(InitError::ReferenceNeedsMoore2 { field: "actions" });
        }
        let n = crate::learners::kind::robot_modules(cfg).ok_or(InitError::ReferenceNeedsSize)?;
        Ok(crate::AnyPolicy::Fixed(policy(n)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cells(modules: &[Dir]) -> [Seen; 8] {
        let mut c = [Seen::Empty; 8];
        for d in modules {
            c[d.index()] = Seen::Module;
        }
        c
    }

    #[test]
    fn the_two_lanes_run_east_and_roll_over_the_front() {
        use Dir::*;
        let rule = two_lane_rule;
        // On the top surface, the cell ahead and the wall ahead below: run East.
        assert_eq!(rule(&cells(&[S, SE, SW, W])), Action::Move(E));
        // At the top front corner: roll down.
        assert_eq!(rule(&cells(&[S, SW, W])), Action::Move(SE));
        // On the bottom surface: run East; at the bottom front corner: roll up.
        assert_eq!(rule(&cells(&[N, NE, NW, W])), Action::Move(E));
        assert_eq!(rule(&cells(&[N, NW, W])), Action::Move(NE));
        // Down the front face.
        assert_eq!(rule(&cells(&[W, SW, NW])), Action::Move(S));
        // Inside the robot, and alone, nothing moves.
        assert_eq!(rule(&cells(&Dir::ALL)), Action::Nop);
        assert_eq!(rule(&cells(&[])), Action::Nop);
    }

    /// `locally_possible` is the lattice's own local rule: on a 3x3 lattice around a
    /// module, for every neighbourhood and action, it agrees with `Lattice::local_check`.
    #[test]
    fn locally_possible_agrees_with_the_lattice() {
        use world_free_check::local;
        for o in 0..256u32 {
            let c = decode(ObservationModel::Moore2, o);
            for a in Action::ALL {
                assert_eq!(
                    locally_possible(&c, a),
                    local(&c, a),
                    "observation {o}, {a:?}"
                );
            }
        }
    }

    /// The lattice's local rule written out again from docs/MODEL.md, section 2, cell by
    /// cell on coordinates (the agent crate does not depend on the world's).
    mod world_free_check {
        use super::*;
        pub fn local(c: &[Seen; 8], a: Action) -> bool {
            let Action::Move(d) = a else { return true };
            let at = |dx: i32, dy: i32| -> bool {
                if dx == 0 && dy == 0 {
                    return true;
                }
                let d = Dir::ALL
                    .into_iter()
                    .find(|d| d.offset() == (dx, dy))
                    .expect("a neighbour");
                c[d.index()] != Seen::Empty
            };
            let (dx, dy) = d.offset();
            if at(dx, dy) {
                return false;
            }
            if dx == 0 || dy == 0 {
                // slide: a wall on one side perpendicular to the move
                let sides = if dx == 0 {
                    [(-1, 0), (1, 0)]
                } else {
                    [(0, 1), (0, -1)]
                };
                sides
                    .into_iter()
                    .any(|(sx, sy)| at(sx, sy) && at(dx + sx, dy + sy))
            } else {
                at(0, dy) != at(dx, 0)
            }
        }
    }

    /// Every move a table asks for is one the lattice rules can allow: a slide has its
    /// wall, a convex move its pivot, on the observation alone (the connectivity rule
    /// needs more than the observation, and may still refuse it). A searched table's
    /// impossible entries are written as `NOP` (the same behaviour: the move fails).
    #[test]
    fn every_chosen_move_is_locally_possible() {
        let tables = [two_lane()]
            .into_iter()
            .chain(SEARCHED.iter().map(|s| s.table.to_vec()));
        for t in tables {
            check_local(&t);
        }
    }

    fn check_local(t: &[u8]) {
        for o in 0..256u32 {
            let c = decode(ObservationModel::Moore2, o);
            let a = Action::ALL[t[o as usize] as usize];
            assert!(
                locally_possible(&c, a),
                "observation {o}: {a:?} can never be legal"
            );
        }
    }

    /// The searched tables are the files of docs/results/reference-gait/tables/.
    #[test]
    fn searched_tables_are_the_committed_files() {
        let files = [
            (
                "searched-6",
                include_str!("../../docs/results/reference-gait/tables/searched-6.txt"),
            ),
            (
                "searched-20",
                include_str!("../../docs/results/reference-gait/tables/searched-20.txt"),
            ),
            (
                "searched-70",
                include_str!("../../docs/results/reference-gait/tables/searched-70.txt"),
            ),
            (
                "searched-200",
                include_str!("../../docs/results/reference-gait/tables/searched-200.txt"),
            ),
            (
                "learned-6",
                include_str!("../../docs/results/reference-gait/tables/learned-6.txt"),
            ),
            (
                "learned-10",
                include_str!("../../docs/results/reference-gait/tables/learned-10.txt"),
            ),
            (
                "learned-20",
                include_str!("../../docs/results/reference-gait/tables/learned-20.txt"),
            ),
            (
                "learned-35",
                include_str!("../../docs/results/reference-gait/tables/learned-35.txt"),
            ),
            (
                "learned-70",
                include_str!("../../docs/results/reference-gait/tables/learned-70.txt"),
            ),
        ];
        assert_eq!(files.len(), SEARCHED.len());
        for (name, text) in files {
            let want: Vec<u8> = text
                .trim()
                .split(',')
                .map(|f| f.parse().expect("an action index"))
                .collect();
            let s = SEARCHED.iter().find(|s| s.name == name).expect("listed");
            assert_eq!(s.table.to_vec(), want, "{name}");
        }
    }

    /// The reference at a size is a table of the candidates, and `policy` plays it.
    #[test]
    fn the_reference_of_each_measured_size_is_a_candidate() {
        for &(n, name) in REFERENCE_BY_SIZE {
            let t = by_name(name).expect("a known candidate");
            assert_eq!(for_modules(n), t);
            assert_eq!(policy(n).choice, t);
        }
    }
}
