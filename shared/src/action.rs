//! The nine actions of a module and the eight lattice directions.

use serde::{Deserialize, Serialize};

/// One of the eight neighbour directions, in the order the observation bits use
/// (model.md section 3): N = 0, NE = 1, E = 2, SE = 3, S = 4, SW = 5, W = 6, NW = 7.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[repr(u8)]
pub enum Dir {
    N = 0,
    NE = 1,
    E = 2,
    SE = 3,
    S = 4,
    SW = 5,
    W = 6,
    NW = 7,
}

impl Dir {
    /// All eight directions in bit order.
    pub const ALL: [Dir; 8] = [
        Dir::N,
        Dir::NE,
        Dir::E,
        Dir::SE,
        Dir::S,
        Dir::SW,
        Dir::W,
        Dir::NW,
    ];

    /// (dx, dy) of one step in this direction; y grows North.
    pub const fn offset(self) -> (i32, i32) {
        match self {
            Dir::N => (0, 1),
            Dir::NE => (1, 1),
            Dir::E => (1, 0),
            Dir::SE => (1, -1),
            Dir::S => (0, -1),
            Dir::SW => (-1, -1),
            Dir::W => (-1, 0),
            Dir::NW => (-1, 1),
        }
    }

    pub const fn index(self) -> usize {
        self as usize
    }

    pub fn from_index(i: usize) -> Option<Dir> {
        Dir::ALL.get(i).copied()
    }

    /// True for N, E, S, W.
    pub const fn is_face(self) -> bool {
        (self as u8) % 2 == 0
    }

    pub const fn name(self) -> &'static str {
        match self {
            Dir::N => "N",
            Dir::NE => "NE",
            Dir::E => "E",
            Dir::SE => "SE",
            Dir::S => "S",
            Dir::SW => "SW",
            Dir::W => "W",
            Dir::NW => "NW",
        }
    }
}

/// A module's action: a move in one of the eight directions or `Nop`.
///
/// The index order (`N NE E SE S SW W NW NOP`, 0..=8) is the column order of every policy
/// table and of `world-server legal-moves`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub enum Action {
    Move(Dir),
    Nop,
}

impl Action {
    /// Number of actions of the synchronous model.
    pub const COUNT: usize = 9;

    /// All nine actions in table order.
    pub const ALL: [Action; 9] = [
        Action::Move(Dir::N),
        Action::Move(Dir::NE),
        Action::Move(Dir::E),
        Action::Move(Dir::SE),
        Action::Move(Dir::S),
        Action::Move(Dir::SW),
        Action::Move(Dir::W),
        Action::Move(Dir::NW),
        Action::Nop,
    ];

    pub const fn index(self) -> usize {
        match self {
            Action::Move(d) => d as usize,
            Action::Nop => 8,
        }
    }

    pub fn from_index(i: usize) -> Option<Action> {
        Action::ALL.get(i).copied()
    }

    pub const fn name(self) -> &'static str {
        match self {
            Action::Move(d) => d.name(),
            Action::Nop => "NOP",
        }
    }

    pub fn parse(s: &str) -> Option<Action> {
        Action::ALL
            .iter()
            .copied()
            .find(|a| a.name().eq_ignore_ascii_case(s))
    }
}

impl std::fmt::Display for Action {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// The actions a policy chooses among: the standard nine, or the asynchronous set of
/// eleven (a reconstruction of the seeds' "2^4 observations, 11 actions"; see docs/MODEL.md).
///
/// The asynchronous set adds two *hold* actions to the nine: `HOLD2` and `HOLD4` leave
/// the module in place (like `NOP`) and make its next action come after 2 and 4 clock
/// periods instead of 1. A module on its own clock cannot rely on a turn order; holding is
/// how it can let its neighbours move first.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum ActionSet {
    #[default]
    Standard,
    Async11,
}

impl ActionSet {
    /// Number of actions (policy columns).
    pub const fn count(self) -> usize {
        match self {
            ActionSet::Standard => 9,
            ActionSet::Async11 => 11,
        }
    }

    /// What action index `i` does to the lattice (the hold actions are `NOP` there).
    #[inline]
    pub fn lattice_action(self, i: usize) -> Action {
        Action::ALL.get(i).copied().unwrap_or(Action::Nop)
    }

    /// How many clock periods until the module's next action after taking index `i`.
    #[inline]
    pub fn hold(self, i: usize) -> u32 {
        match (self, i) {
            (ActionSet::Async11, 9) => 2,
            (ActionSet::Async11, 10) => 4,
            _ => 1,
        }
    }

    /// The name of action index `i`.
    pub fn name(self, i: usize) -> &'static str {
        match i {
            9 => "HOLD2",
            10 => "HOLD4",
            _ => self.lattice_action(i).name(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn indices_round_trip() {
        for (i, a) in Action::ALL.iter().enumerate() {
            assert_eq!(a.index(), i);
            assert_eq!(Action::from_index(i), Some(*a));
            assert_eq!(Action::parse(a.name()), Some(*a));
        }
        assert_eq!(Action::from_index(9), None);
    }

    #[test]
    fn action_sets() {
        assert_eq!(ActionSet::Standard.count(), 9);
        assert_eq!(ActionSet::Async11.count(), 11);
        for i in 0..9 {
            assert_eq!(ActionSet::Async11.lattice_action(i), Action::ALL[i]);
            assert_eq!(ActionSet::Async11.hold(i), 1);
        }
        assert_eq!(ActionSet::Async11.lattice_action(10), Action::Nop);
        assert_eq!(ActionSet::Async11.hold(9), 2);
        assert_eq!(ActionSet::Async11.hold(10), 4);
        assert_eq!(ActionSet::Async11.name(9), "HOLD2");
    }

    #[test]
    fn offsets_are_unit_and_distinct() {
        let mut seen = std::collections::HashSet::new();
        for d in Dir::ALL {
            let (dx, dy) = d.offset();
            assert!(dx.abs() <= 1 && dy.abs() <= 1 && (dx, dy) != (0, 0));
            assert_eq!(d.is_face(), dx == 0 || dy == 0);
            assert!(seen.insert((dx, dy)));
        }
    }
}
