//! The eight symmetries of the square lattice (rotations and reflections), for tests of
//! the rules' symmetry and for feature sets.

use crate::lattice::Pos;
use shared::Dir;

/// One of the 8 symmetries: `rot` quarter turns counter-clockwise after an optional
/// mirror in the y axis (x -> -x).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Symmetry {
    pub mirror: bool,
    pub rot: u8,
}

impl Symmetry {
    pub fn all() -> impl Iterator<Item = Symmetry> {
        (0..8).map(|k| Symmetry {
            mirror: k >= 4,
            rot: (k % 4) as u8,
        })
    }

    pub fn apply(self, p: Pos) -> Pos {
        let (mut x, mut y) = (p.x, p.y);
        if self.mirror {
            x = -x;
        }
        for _ in 0..self.rot {
            (x, y) = (-y, x);
        }
        Pos::new(x, y)
    }

    pub fn apply_dir(self, d: Dir) -> Dir {
        let (dx, dy) = d.offset();
        let q = self.apply(Pos::new(dx, dy));
        Dir::ALL
            .into_iter()
            .find(|e| e.offset() == (q.x, q.y))
            .expect("a symmetry maps directions to directions")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn symmetries_are_distinct_bijections_on_directions() {
        let mut images = std::collections::HashSet::new();
        for s in Symmetry::all() {
            let img: Vec<Dir> = Dir::ALL.iter().map(|d| s.apply_dir(*d)).collect();
            let mut sorted = img.clone();
            sorted.sort();
            assert_eq!(sorted, Dir::ALL.to_vec());
            images.insert(img);
        }
        assert_eq!(images.len(), 8);
    }
}
