//! Exact connectivity checks that stay cheap on large robots.
//!
//! A move keeps the robot connected when the modules other than the mover are connected
//! on their own (the target's contact is checked in `rules`). Since the robot is connected
//! before the move, only the mover's removal can split it, and usually a look at its eight
//! neighbours settles that: if the module neighbours of its faces are joined around its
//! ring of neighbours, removing it cannot disconnect anything. Only otherwise do we search,
//! with one breadth-first search per face-neighbour group run in lockstep: the search stops
//! as soon as the groups meet (connected) or one group runs out of cells (disconnected), so
//! it costs the size of the smaller side, not of the robot.

use crate::lattice::{Lattice, Pos, EMPTY, OBSTACLE};
use shared::Dir;

#[inline]
fn is_module(raw: u32) -> bool {
    raw < OBSTACLE
}

/// True when the modules other than `id` are face-connected, given that all modules are.
pub fn connected_without(l: &mut Lattice, id: u32) -> bool {
    if l.modules.len() <= 2 {
        return true;
    }
    let p = l.position(id);
    let mut ring = 0u8; // bit i: neighbour Dir i is a module
    for (i, r) in l.ring_raw(p).into_iter().enumerate() {
        ring |= u8::from(is_module(r)) << i;
    }
    let faces = ring & 0b0101_0101;
    if faces.count_ones() <= 1 {
        return true;
    }
    // Label the runs of consecutive module cells around the ring.
    let groups = face_groups(ring);
    if groups.len() <= 1 {
        return true;
    }
    lockstep_search(l, p, &groups)
}

/// At most four face directions, without a heap allocation (this runs on most moves).
#[derive(Clone, Copy, Debug)]
struct Groups {
    dirs: [Dir; 4],
    len: usize,
}

impl Groups {
    fn new() -> Groups {
        Groups {
            dirs: [Dir::N; 4],
            len: 0,
        }
    }

    fn push(&mut self, d: Dir) {
        self.dirs[self.len] = d;
        self.len += 1;
    }
}

impl std::ops::Deref for Groups {
    type Target = [Dir];
    fn deref(&self) -> &[Dir] {
        &self.dirs[..self.len]
    }
}

/// The face neighbours (as directions), one per run of consecutive module cells of the
/// ring that contains a face neighbour.
fn face_groups(ring: u8) -> Groups {
    let mut out = Groups::new();
    if ring == 0xFF {
        out.push(Dir::N);
        return out;
    }
    // Start just after an empty cell so that runs do not wrap.
    let start = (0..8).find(|&i| ring >> i & 1 == 0).unwrap_or(0);
    let mut in_run = false;
    let mut run_has_face: Option<Dir> = None;
    for k in 1..=8 {
        let i = (start + k) % 8;
        let on = ring >> i & 1 == 1;
        if on {
            in_run = true;
            if i % 2 == 0 && run_has_face.is_none() {
                run_has_face = Dir::from_index(i);
            }
        } else if in_run {
            if let Some(d) = run_has_face.take() {
                out.push(d);
            }
            in_run = false;
        }
    }
    if let Some(d) = run_has_face {
        out.push(d);
    }
    out
}

fn lockstep_search(l: &mut Lattice, p: Pos, groups: &[Dir]) -> bool {
    l.scratch.searches += 1;
    let k = groups.len();
    l.scratch.generation = l.scratch.generation.wrapping_add(1);
    if l.scratch.generation == 0 {
        l.scratch.stamp.iter_mut().for_each(|s| *s = 0);
        l.scratch.generation = 1;
    }
    let gen = l.scratch.generation;
    let w = l.w as isize;
    let skip = l.index(p);
    let mut parent = [0usize, 1, 2, 3];
    fn find(parent: &mut [usize; 4], mut g: usize) -> usize {
        while parent[g] != g {
            parent[g] = parent[parent[g]];
            g = parent[g];
        }
        g
    }
    let mut heads = [0usize; 4];
    let mut sets = k;
    for (g, d) in groups.iter().enumerate() {
        let c = l.index(p.step(*d));
        l.scratch.queues[g].clear();
        l.scratch.queues[g].push(c as u32);
        l.scratch.stamp[c] = gen;
        l.scratch.label[c] = g as u8;
    }
    let steps = [w, 1, -w, -1];
    loop {
        // `g` names a group: it indexes its queue and its head, and is its label.
        #[allow(clippy::needless_range_loop)]
        for g in 0..k {
            let Some(&c) = l.scratch.queues[g].get(heads[g]) else {
                continue;
            };
            heads[g] += 1;
            for s in steps {
                let nb = (c as isize + s) as usize;
                // The grid always keeps free cells around every module, so `nb` is inside.
                if nb == skip || !is_module(l.cells[nb]) {
                    continue;
                }
                if l.scratch.stamp[nb] == gen {
                    let a = find(&mut parent, g);
                    let b = find(&mut parent, l.scratch.label[nb] as usize);
                    if a != b {
                        parent[a] = b;
                        sets -= 1;
                        if sets == 1 {
                            return true;
                        }
                    }
                } else {
                    l.scratch.stamp[nb] = gen;
                    l.scratch.label[nb] = g as u8;
                    l.scratch.queues[g].push(nb as u32);
                }
            }
        }
        // A set of groups all of whose queues are exhausted is a whole component.
        for g in 0..k {
            let r = find(&mut parent, g);
            let exhausted = (0..k)
                .filter(|&h| find(&mut parent, h) == r)
                .all(|h| heads[h] >= l.scratch.queues[h].len());
            if exhausted {
                return false;
            }
        }
    }
}

impl Lattice {
    /// True when the modules are face-connected (obstacles do not connect).
    pub fn is_connected(&self) -> bool {
        all_connected(self)
    }
}

/// Full check: every module reachable from module 0 through faces (a plain search).
pub fn all_connected(l: &Lattice) -> bool {
    components(l) <= 1
}

/// Number of face-connected components of the modules.
pub fn components(l: &Lattice) -> usize {
    let n = l.modules.len();
    let mut seen = vec![false; n];
    let mut count = 0;
    let mut stack = Vec::new();
    for start in 0..n {
        if seen[start] {
            continue;
        }
        count += 1;
        seen[start] = true;
        stack.push(start as u32);
        while let Some(id) = stack.pop() {
            let p = l.position(id);
            for d in [Dir::N, Dir::E, Dir::S, Dir::W] {
                let r = l.raw(p.step(d));
                if r != EMPTY && r != OBSTACLE && !seen[r as usize] {
                    seen[r as usize] = true;
                    stack.push(r);
                }
            }
        }
    }
    count
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::format::parse_lattice;

    fn lat(s: &str) -> Lattice {
        parse_lattice(s, "t").expect("fixture parses")
    }

    fn slow_connected_without(l: &Lattice, id: u32) -> bool {
        let mut m: Vec<Pos> = l.positions().to_vec();
        m.remove(id as usize);
        components(&Lattice::new(m, vec![])) <= 1
    }

    #[test]
    fn groups_of_the_ring() {
        assert_eq!(face_groups(0b0000_0111).len(), 1); // N, NE, E
        assert_eq!(face_groups(0b0000_0101).len(), 2); // N and E, NE empty
        assert_eq!(face_groups(0b0001_0001).len(), 2); // N and S only
        assert_eq!(face_groups(0xFF).len(), 1);
        assert_eq!(face_groups(0b0101_0101).len(), 4); // a plus sign
        assert_eq!(face_groups(0b1100_0001).len(), 1); // W, NW, N wraps around
    }

    #[test]
    fn loop_and_bridge() {
        // A ring of modules: removing any one keeps the rest connected.
        let l = lat("###\n#.#\n###\n");
        let mut l2 = l.clone();
        for id in 0..l.module_count() as u32 {
            assert!(connected_without(&mut l2, id), "ring module {id}");
        }
        // A bridge: the middle of a line disconnects.
        let mut l = lat("#####\n");
        assert!(!connected_without(&mut l, 2));
        assert!(connected_without(&mut l, 0));
    }

    #[test]
    fn agrees_with_a_plain_search_on_many_shapes() {
        let shapes = [
            "#.#\n###\n#.#\n",
            "##.##\n#...#\n#####\n",
            "####\n#..#\n#.##\n###.\n",
            "..#..\n.###.\n##.##\n.###.\n..#..\n",
            "#.#.#\n#####\n",
        ];
        for s in shapes {
            let mut l = lat(s);
            for id in 0..l.module_count() as u32 {
                let want = slow_connected_without(&l, id);
                assert_eq!(connected_without(&mut l, id), want, "{s} module {id}");
            }
        }
    }
}
