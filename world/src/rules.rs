//! When a move is legal (model.md section 2) and what executing it does.

use crate::connectivity::connected_without;
use crate::lattice::{Lattice, Pos};
use shared::{Action, Dir};

/// Why an action fails (the module then stays where it is).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Illegal {
    /// The target cell is not empty.
    Occupied,
    /// A slide with no two-cell wall on either side.
    NoWall,
    /// A convex move with no pivot (or with both cells beside it blocked).
    NoPivot,
    /// The target would touch no other module.
    Detached,
    /// The other modules would fall apart.
    Disconnects,
}

/// The two directions perpendicular to a face direction.
const fn sides(d: Dir) -> (Dir, Dir) {
    match d {
        Dir::N | Dir::S => (Dir::W, Dir::E),
        _ => (Dir::N, Dir::S),
    }
}

/// Vertical and horizontal parts of a corner direction.
const fn parts(d: Dir) -> (Dir, Dir) {
    match d {
        Dir::NE => (Dir::N, Dir::E),
        Dir::SE => (Dir::S, Dir::E),
        Dir::SW => (Dir::S, Dir::W),
        _ => (Dir::N, Dir::W),
    }
}

impl Lattice {
    /// The local (physical) condition of a move, without the connectivity rule:
    /// the target cell, or why not.
    #[inline]
    pub fn local_check(&self, p: Pos, d: Dir) -> Result<Pos, Illegal> {
        if d.is_face() {
            let t = p.step(d);
            if !self.is_empty(t) {
                return Err(Illegal::Occupied);
            }
            let (a, b) = sides(d);
            let wall = |s: Dir| self.is_solid(p.step(s)) && self.is_solid(t.step(s));
            if wall(a) || wall(b) {
                Ok(t)
            } else {
                Err(Illegal::NoWall)
            }
        } else {
            let (u, v) = parts(d);
            let t = p.step(u).step(v);
            if !self.is_empty(t) {
                return Err(Illegal::Occupied);
            }
            let pu = self.is_solid(p.step(u));
            let pv = self.is_solid(p.step(v));
            if pu != pv {
                Ok(t)
            } else {
                Err(Illegal::NoPivot)
            }
        }
    }

    /// Whether module `id` may take `action` now; `Ok(target)` if so (`NOP`: its own cell).
    /// Takes `&mut self` only for the connectivity search's scratch buffers.
    pub fn check(&mut self, id: u32, action: Action) -> Result<Pos, Illegal> {
        let p = self.position(id);
        let Action::Move(d) = action else {
            return Ok(p);
        };
        let t = self.local_check(p, d)?;
        if self.module_count() > 1 {
            let touches = [Dir::N, Dir::E, Dir::S, Dir::W].into_iter().any(|f| {
                let q = t.step(f);
                q != p && self.is_module(q)
            });
            if !touches {
                return Err(Illegal::Detached);
            }
            if !connected_without(self, id) {
                return Err(Illegal::Disconnects);
            }
        }
        Ok(t)
    }

    /// Executes `action` for module `id` if it is legal; a failed action leaves the module
    /// in place. Returns whether the module moved (`NOP` never moves).
    pub fn try_move(&mut self, id: u32, action: Action) -> bool {
        if action == Action::Nop {
            return false;
        }
        match self.check(id, action) {
            Ok(t) => {
                self.relocate(id, t);
                true
            }
            Err(_) => false,
        }
    }

    /// The legal actions of module `id` among `N NE E SE S SW W NW` (NOP omitted), in order.
    pub fn legal_moves(&mut self, id: u32) -> Vec<Action> {
        Action::ALL[..8]
            .iter()
            .copied()
            .filter(|a| self.check(id, *a).is_ok())
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::format::parse_lattice;
    use shared::Dir::*;

    fn lat(s: &str) -> Lattice {
        parse_lattice(s, "t").expect("fixture parses")
    }

    /// The id of the module at (x, y).
    fn at(l: &Lattice, x: i32, y: i32) -> u32 {
        l.positions()
            .iter()
            .position(|p| *p == Pos::new(x, y))
            .expect("a module there") as u32
    }

    fn check(l: &mut Lattice, x: i32, y: i32, d: Dir) -> Result<Pos, Illegal> {
        let id = at(l, x, y);
        l.check(id, Action::Move(d))
    }

    #[test]
    fn slide_needs_a_two_cell_wall() {
        // Module at (0,1) on top of a 2-wide base: slides E along the base's top.
        let mut l = lat("#.\n##\n");
        assert_eq!(check(&mut l, 0, 1, E), Ok(Pos::new(1, 1)));
        // Alone on a one-cell pillar: no wall for an E slide.
        let mut l = lat("#.\n#.\n");
        assert_eq!(check(&mut l, 0, 1, E), Err(Illegal::NoWall));
        // Into an occupied cell.
        let mut l = lat("##\n##\n");
        assert_eq!(check(&mut l, 0, 1, E), Err(Illegal::Occupied));
    }

    #[test]
    fn slide_may_lean_on_obstacles() {
        let mut l = lat("#.\nXX\n");
        // A single module has no connectivity rule; it slides along the obstacle wall.
        assert_eq!(check(&mut l, 0, 1, E), Ok(Pos::new(1, 1)));
    }

    #[test]
    fn convex_move_over_a_pivot() {
        // (1,1) rolls SE over its pivot below it, to (2,0) beside the base.
        let mut l = lat(".#\n##\n");
        assert_eq!(check(&mut l, 1, 1, SE), Ok(Pos::new(2, 0)));
        let mut l = lat("..#\n###\n");
        assert_eq!(check(&mut l, 2, 1, SE), Ok(Pos::new(3, 0)));
        // Both cells beside the path empty: nothing to rotate over.
        let mut l = lat("##.\n###\n");
        assert_eq!(check(&mut l, 1, 1, NE), Err(Illegal::NoPivot));
        // Both cells beside the path solid: the module would pass through a corner.
        let mut l = lat(".#\n##\n#.\n");
        assert_eq!(check(&mut l, 0, 1, SE), Err(Illegal::NoPivot));
        // Into an occupied cell.
        let mut l = lat("##\n##\n");
        assert_eq!(check(&mut l, 0, 0, NE), Err(Illegal::Occupied));
    }

    #[test]
    fn connectivity_is_enforced() {
        // (0,1) may slide E on the wall below, but (0,2) would be cut off.
        let mut l = lat("#.\n#.\n##\n");
        assert_eq!(check(&mut l, 0, 1, E), Err(Illegal::Disconnects));
        // The middle bottom module holds the other three together: every move fails.
        let mut l = lat(".#.\n###\n");
        for d in Dir::ALL {
            assert!(check(&mut l, 1, 0, d).is_err(), "{d:?}");
        }
        // Rolling over an obstacle pivot to a cell that touches no module.
        let mut l = lat("#X\n#.\n");
        assert_eq!(check(&mut l, 0, 1, NE), Err(Illegal::Detached));
        // A lone module ignores the connectivity rule.
        let mut l = lat("#X\n");
        assert_eq!(check(&mut l, 0, 0, NE), Ok(Pos::new(1, 1)));
    }

    #[test]
    fn failed_action_leaves_module_in_place() {
        let mut l = lat("##\n##\n");
        let id = at(&l, 0, 0);
        assert!(!l.try_move(id, Action::Move(S)));
        assert_eq!(l.position(id), Pos::new(0, 0));
        assert!(!l.try_move(id, Action::Nop));
    }

    #[test]
    fn legal_moves_of_a_two_by_three() {
        let mut l = lat("###\n###\n");
        let top_left = at(&l, 0, 1);
        // The top-left corner can roll NE over (1,1)? NE: u=N empty, v=E solid: yes, target
        // (1,2) touches (1,1). N: slide needs a wall E at (1,1) and (1,2): (1,2) empty: no.
        // W: slide needs wall S at (0,0),( -1,0): no. SW: u=S solid, v=W empty: target
        // (-1,0) touches (0,0): yes. NW: both empty: no.
        assert_eq!(
            l.legal_moves(top_left),
            vec![Action::Move(NE), Action::Move(SW)]
        );
    }
}
