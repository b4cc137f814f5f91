//! Property tests of the lattice rules.

use proptest::prelude::*;
use shared::{Action, Dir};
use world::connectivity::components;
use world::transform::Symmetry;
use world::{Cell, Lattice, Pos};

/// A random face-connected robot of `n` modules grown from (0,0), plus obstacles.
fn robot() -> impl Strategy<Value = (Vec<Pos>, Vec<Pos>)> {
    (
        1usize..16,
        prop::collection::vec(any::<u32>(), 40),
        0usize..6,
    )
        .prop_map(|(n, picks, n_obs)| {
            let mut cells = vec![Pos::new(0, 0)];
            let mut k = 0;
            while cells.len() < n {
                let r = picks[k % picks.len()] as usize + k;
                k += 1;
                let base = cells[r % cells.len()];
                let d = [Dir::N, Dir::E, Dir::S, Dir::W][(r / 7) % 4];
                let c = base.step(d);
                if !cells.contains(&c) {
                    cells.push(c);
                }
            }
            let mut obstacles = Vec::new();
            for i in 0..n_obs {
                let r = picks[(i * 3 + 1) % picks.len()] as i32;
                let p = Pos::new(r % 9 - 4, (r / 9) % 9 - 4);
                if !cells.contains(&p) && !obstacles.contains(&p) {
                    obstacles.push(p);
                }
            }
            (cells, obstacles)
        })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(300))]

    #[test]
    fn legality_is_symmetric_under_the_eight_symmetries((mods, obs) in robot()) {
        let mut base = Lattice::new(mods.clone(), obs.clone());
        for s in Symmetry::all() {
            let mut t = Lattice::new(
                mods.iter().map(|p| s.apply(*p)).collect(),
                obs.iter().map(|p| s.apply(*p)).collect(),
            );
            for id in 0..mods.len() as u32 {
                for d in Dir::ALL {
                    let a = base.check(id, Action::Move(d)).map(|p| s.apply(p));
                    let b = t.check(id, Action::Move(s.apply_dir(d)));
                    prop_assert_eq!(a.is_ok(), b.is_ok(), "{:?} {:?} module {} {:?}", s, mods, id, d);
                    if let (Ok(pa), Ok(pb)) = (a, b) {
                        prop_assert_eq!(pa, pb);
                    }
                }
            }
        }
    }

    #[test]
    fn legal_moves_keep_the_robot_whole((mods, obs) in robot(), choices in prop::collection::vec((any::<u32>(), 0usize..9), 1..120)) {
        let mut l = Lattice::new(mods.clone(), obs.clone());
        let n = mods.len();
        for (who, a) in choices {
            let id = who % n as u32;
            let before = l.position(id);
            let legal = l.check(id, Action::ALL[a]);
            let moved = l.try_move(id, Action::ALL[a]);
            prop_assert_eq!(moved, legal.is_ok() && Action::ALL[a] != Action::Nop);
            if !moved {
                prop_assert_eq!(l.position(id), before);
            }
            prop_assert_eq!(l.module_count(), n);
            prop_assert_eq!(components(&l), 1);
            for (i, p) in l.positions().iter().enumerate() {
                prop_assert_eq!(l.cell(*p), Cell::Module(i as u32));
                prop_assert!(!obs.contains(p));
            }
            for o in &obs {
                prop_assert_eq!(l.cell(*o), Cell::Obstacle);
            }
        }
    }

    #[test]
    fn fast_connectivity_matches_a_full_search((mods, obs) in robot()) {
        let mut l = Lattice::new(mods.clone(), obs);
        for id in 0..mods.len() as u32 {
            let mut rest = mods.clone();
            rest.remove(id as usize);
            let want = rest.is_empty() || components(&Lattice::new(rest, vec![])) == 1;
            prop_assert_eq!(world::connectivity::connected_without(&mut l, id), want);
        }
    }
}
