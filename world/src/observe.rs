//! What a module sees: its neighbourhood encoded by an observation model (model.md §3).

use crate::lattice::{Lattice, Pos, EMPTY, OBSTACLE};
use shared::{Dir, ObservationModel};

impl Lattice {
    /// The observation of the module at `p` under `model`.
    #[inline]
    pub fn observe_at(&self, p: Pos, model: ObservationModel) -> u32 {
        match model {
            ObservationModel::Moore2 => {
                let ring = self.ring_raw(p);
                let mut o = 0;
                for (i, r) in ring.into_iter().enumerate() {
                    o |= u32::from(r < OBSTACLE) << i;
                }
                o
            }
            ObservationModel::Moore3 => {
                let mut o = 0;
                for d in Dir::ALL.iter().rev() {
                    let digit = match self.raw(p.step(*d)) {
                        EMPTY => 0,
                        OBSTACLE => 2,
                        _ => 1,
                    };
                    o = o * 3 + digit;
                }
                o
            }
            ObservationModel::VonNeumann => {
                let mut o = 0;
                for (k, d) in [Dir::N, Dir::E, Dir::S, Dir::W].into_iter().enumerate() {
                    o |= u32::from(self.raw(p.step(d)) < OBSTACLE) << k;
                }
                o
            }
        }
    }

    /// The observation of module `id`.
    #[inline]
    pub fn observe(&self, id: u32, model: ObservationModel) -> u32 {
        self.observe_at(self.position(id), model)
    }
}

#[cfg(test)]
mod tests {
    use crate::format::parse_lattice;
    use shared::observation::{decode, Seen};
    use shared::ObservationModel::*;

    #[test]
    fn encodings_of_a_known_neighbourhood() {
        // Centre module (1,1): N (1,2) module, E (2,1) obstacle, S (1,0) module, NW (0,2).
        let l = parse_lattice("##.\n.#X\n.#.\n", "t").expect("fixture");
        let id = l
            .positions()
            .iter()
            .position(|p| p.x == 1 && p.y == 1)
            .expect("centre") as u32;
        assert_eq!(l.observe(id, Moore2), 1 | 1 << 4 | 1 << 7);
        assert_eq!(l.observe(id, VonNeumann), 1 | 1 << 2);
        let m3 = l.observe(id, Moore3);
        let cells = decode(Moore3, m3);
        assert_eq!(cells[0], Seen::Module);
        assert_eq!(cells[2], Seen::Obstacle);
        assert_eq!(cells[4], Seen::Module);
        assert_eq!(cells[7], Seen::Module);
        assert_eq!(cells[1], Seen::Empty);
        // Moore-2 sees the obstacle as empty.
        assert_eq!(decode(Moore2, l.observe(id, Moore2))[2], Seen::Empty);
    }
}
