//! The lattice: a dense grid around the robot, module positions by id, obstacles.

use shared::Dir;

/// A lattice cell's coordinates: x grows East, y grows North.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Pos {
    pub x: i32,
    pub y: i32,
}

impl Pos {
    pub const fn new(x: i32, y: i32) -> Pos {
        Pos { x, y }
    }

    #[inline]
    pub const fn step(self, d: Dir) -> Pos {
        let (dx, dy) = d.offset();
        Pos {
            x: self.x + dx,
            y: self.y + dy,
        }
    }
}

/// What a cell holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Cell {
    Empty,
    Obstacle,
    Module(u32),
}

pub(crate) const EMPTY: u32 = u32::MAX;
pub(crate) const OBSTACLE: u32 = u32::MAX - 1;

/// Free cells kept between the robot and the grid's edge; when a module comes closer than
/// this, the grid grows. Neighbourhood reads of a module and of its target never leave it.
const EDGE: i32 = 3;

/// Reusable buffers for the connectivity searches (`connectivity.rs`) (generation-stamped, so nothing is cleared per call).
#[derive(Clone, Debug, Default)]
pub struct Scratch {
    pub(crate) stamp: Vec<u32>,
    pub(crate) label: Vec<u8>,
    pub(crate) generation: u32,
    pub(crate) queues: [Vec<u32>; 4],
    /// How many checks needed a search (for benchmarks and tests).
    pub searches: u64,
}

impl Scratch {
    /// Becomes equivalent to `src` (same grid size, same count of searches), keeping its
    /// own buffers when the size matches: stamps older than the generation mean nothing.
    pub(crate) fn reset_from(&mut self, src: &Scratch) {
        if self.stamp.len() != src.stamp.len() {
            self.stamp.clone_from(&src.stamp);
            self.label.clone_from(&src.label);
            self.generation = src.generation;
        }
        self.searches = src.searches;
    }

    pub(crate) fn resize(&mut self, cells: usize) {
        self.stamp = vec![0; cells];
        self.label = vec![0; cells];
        self.generation = 0;
    }
}

/// The world's state. Module ids are `0..n`, in the order the robot was given (for a
/// lattice file: sorted by x, then y).
#[derive(Debug)]
pub struct Lattice {
    pub(crate) w: i32,
    pub(crate) h: i32,
    pub(crate) ox: i32,
    pub(crate) oy: i32,
    pub(crate) cells: Vec<u32>,
    pub(crate) modules: Vec<Pos>,
    obstacles: Vec<Pos>,
    pub(crate) scratch: Scratch,
}

impl Clone for Lattice {
    fn clone(&self) -> Lattice {
        Lattice {
            w: self.w,
            h: self.h,
            ox: self.ox,
            oy: self.oy,
            cells: self.cells.clone(),
            modules: self.modules.clone(),
            obstacles: self.obstacles.clone(),
            scratch: self.scratch.clone(),
        }
    }

    /// Reuses this lattice's buffers (the engine resets to the initial lattice at every
    /// episode's start: no allocation, and the search scratch is kept when the grid has
    /// the same size, its generation stamps staying valid).
    fn clone_from(&mut self, src: &Lattice) {
        self.w = src.w;
        self.h = src.h;
        self.ox = src.ox;
        self.oy = src.oy;
        self.cells.clone_from(&src.cells);
        self.modules.clone_from(&src.modules);
        self.obstacles.clone_from(&src.obstacles);
        self.scratch.reset_from(&src.scratch);
    }
}

impl Lattice {
    /// A lattice with these modules (ids in the given order) and obstacles. The caller
    /// guarantees no two share a cell (the parser checks it).
    pub fn new(modules: Vec<Pos>, obstacles: Vec<Pos>) -> Lattice {
        let mut l = Lattice {
            w: 0,
            h: 0,
            ox: 0,
            oy: 0,
            cells: Vec::new(),
            modules,
            obstacles,
            scratch: Default::default(),
        };
        l.rebuild(16);
        l
    }

    /// A compact rectangle of `n` modules: `h = floor(sqrt(n))` rows of `w = ceil(n / h)`,
    /// filled row by row from the bottom-left (3x2 for 6 modules, 5x4 for 20, 9 wide and
    /// 8 high with a top row of 7 for 70). Ids go row by row too, sorted by x then y after.
    pub fn rectangle(n: u32) -> Lattice {
        Lattice::new(rectangle_positions(n), Vec::new())
    }

    /// Lays the grid anew with `margin` free cells around everything.
    fn rebuild(&mut self, margin: i32) {
        let all = self.modules.iter().chain(self.obstacles.iter());
        let (mut x0, mut y0, mut x1, mut y1) = (0, 0, 0, 0);
        for (i, p) in all.enumerate() {
            if i == 0 {
                (x0, y0, x1, y1) = (p.x, p.y, p.x, p.y);
            } else {
                x0 = x0.min(p.x);
                y0 = y0.min(p.y);
                x1 = x1.max(p.x);
                y1 = y1.max(p.y);
            }
        }
        self.ox = x0 - margin;
        self.oy = y0 - margin;
        self.w = x1 - x0 + 1 + 2 * margin;
        self.h = y1 - y0 + 1 + 2 * margin;
        self.cells = vec![EMPTY; (self.w * self.h) as usize];
        for i in 0..self.obstacles.len() {
            let k = self.index(self.obstacles[i]);
            self.cells[k] = OBSTACLE;
        }
        for (id, p) in self.modules.clone().into_iter().enumerate() {
            let k = self.index(p);
            self.cells[k] = id as u32;
        }
        self.scratch.resize(self.cells.len());
    }

    #[inline]
    pub(crate) fn index(&self, p: Pos) -> usize {
        ((p.y - self.oy) * self.w + (p.x - self.ox)) as usize
    }

    #[inline]
    pub(crate) fn in_grid(&self, p: Pos) -> bool {
        p.x >= self.ox && p.y >= self.oy && p.x < self.ox + self.w && p.y < self.oy + self.h
    }

    #[inline]
    pub(crate) fn raw(&self, p: Pos) -> u32 {
        if self.in_grid(p) {
            self.cells[self.index(p)]
        } else {
            EMPTY
        }
    }

    /// Whether all 8 neighbours of `p` are inside the grid (always true for a module:
    /// the grid keeps free cells around the robot).
    #[inline]
    pub(crate) fn interior(&self, p: Pos) -> bool {
        p.x > self.ox && p.y > self.oy && p.x < self.ox + self.w - 1 && p.y < self.oy + self.h - 1
    }

    /// The raw contents of `p`'s 8 neighbours, in `Dir::ALL` order: one index computation
    /// and eight loads when `p` is inside the grid (the hot path of observing and of the
    /// connectivity check), cell by cell otherwise.
    #[inline]
    pub(crate) fn ring_raw(&self, p: Pos) -> [u32; 8] {
        if self.interior(p) {
            let k = self.index(p);
            let w = self.w as usize;
            let c = &self.cells[k - w - 1..k + w + 2];
            let (s, m, n) = (0, w, 2 * w);
            // N NE E SE S SW W NW
            [
                c[n + 1],
                c[n + 2],
                c[m + 2],
                c[s + 2],
                c[s + 1],
                c[s],
                c[m],
                c[n],
            ]
        } else {
            Dir::ALL.map(|d| self.raw(p.step(d)))
        }
    }

    /// What cell `p` holds (cells beyond the grid are empty).
    pub fn cell(&self, p: Pos) -> Cell {
        match self.raw(p) {
            EMPTY => Cell::Empty,
            OBSTACLE => Cell::Obstacle,
            id => Cell::Module(id),
        }
    }

    #[inline]
    pub fn is_empty(&self, p: Pos) -> bool {
        self.raw(p) == EMPTY
    }

    #[inline]
    pub fn is_module(&self, p: Pos) -> bool {
        self.raw(p) < OBSTACLE
    }

    /// Module or obstacle: what a slide can lean on and a convex move can pivot on.
    #[inline]
    pub fn is_solid(&self, p: Pos) -> bool {
        self.raw(p) != EMPTY
    }

    pub fn module_count(&self) -> usize {
        self.modules.len()
    }

    /// Position of module `id`.
    #[inline]
    pub fn position(&self, id: u32) -> Pos {
        self.modules[id as usize]
    }

    pub fn positions(&self) -> &[Pos] {
        &self.modules
    }

    pub fn obstacles(&self) -> &[Pos] {
        &self.obstacles
    }

    /// Sum of the modules' x coordinates (the reward is its change divided by n).
    pub fn sum_x(&self) -> i64 {
        self.modules.iter().map(|p| i64::from(p.x)).sum()
    }

    /// Mean x of the modules: the x of the centre of mass.
    pub fn center_x(&self) -> f64 {
        self.sum_x() as f64 / self.modules.len().max(1) as f64
    }

    /// Moves module `id` to the empty cell `to`, no questions asked (rules are in `rules`).
    pub(crate) fn relocate(&mut self, id: u32, to: Pos) {
        let from = self.modules[id as usize];
        let kf = self.index(from);
        self.cells[kf] = EMPTY;
        self.modules[id as usize] = to;
        if to.x - self.ox < EDGE
            || to.y - self.oy < EDGE
            || self.ox + self.w - 1 - to.x < EDGE
            || self.oy + self.h - 1 - to.y < EDGE
        {
            let margin = 16.max(self.w.max(self.h) / 2);
            self.rebuild(margin);
        } else {
            let kt = self.index(to);
            self.cells[kt] = id;
        }
    }

    /// Adds a module (it gets the next id) at an empty cell.
    pub fn add_module(&mut self, p: Pos) -> u32 {
        self.modules.push(p);
        self.rebuild(16);
        (self.modules.len() - 1) as u32
    }

    /// The smallest box holding every module and obstacle: (south-west, north-east).
    pub fn bounding_box(&self) -> (Pos, Pos) {
        let mut lo = Pos::new(i32::MAX, i32::MAX);
        let mut hi = Pos::new(i32::MIN, i32::MIN);
        for p in self.modules.iter().chain(self.obstacles.iter()) {
            lo.x = lo.x.min(p.x);
            lo.y = lo.y.min(p.y);
            hi.x = hi.x.max(p.x);
            hi.y = hi.y.max(p.y);
        }
        (lo, hi)
    }
}

/// The cells of the compact rectangle of `n` modules (see [`Lattice::rectangle`]).
pub fn rectangle_positions(n: u32) -> Vec<Pos> {
    let n = n.max(1) as i32;
    let h = (f64::from(n).sqrt().floor() as i32).max(1);
    let w = (n + h - 1) / h;
    let mut v: Vec<Pos> = (0..n).map(|i| Pos::new(i % w, i / w)).collect();
    v.sort();
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rectangles() {
        let r = rectangle_positions(6);
        assert_eq!(r.len(), 6);
        assert!(r.iter().all(|p| p.x < 3 && p.y < 2));
        let r = rectangle_positions(70);
        assert_eq!(r.len(), 70);
        assert!(r.iter().all(|p| p.x < 9 && p.y < 8));
        for n in 1..200 {
            assert!(Lattice::rectangle(n).is_connected(), "{n}");
        }
    }

    #[test]
    fn grid_grows_when_a_module_nears_the_edge() {
        let mut l = Lattice::rectangle(2);
        let far = Pos::new(l.ox + l.w - 2, 0);
        l.relocate(1, far);
        assert_eq!(l.position(1), far);
        assert_eq!(l.cell(far), Cell::Module(1));
        assert!(l.in_grid(far.step(Dir::E).step(Dir::E).step(Dir::E)));
        assert_eq!(l.cell(Pos::new(1, 0)), Cell::Empty);
    }
}
