//! The local-optimum detector: did a run's learned policy end in a local optimum?
//!
//! Definition (also docs/MODEL.md, "Local optima"). The learned policy is run, without
//! learning, for `episodes` evaluation episodes of T rounds from the run's initial robot,
//! at the temperature of the run's last episode, each episode seeded from the run's seed
//! (`Stream::Aux(EVAL_STREAM + k)`). Each evaluation episode is classed:
//!
//! - **walk**: the robot's centre of mass moved at least `stall_cells` East over the
//!   second half of the episode (rounds T/2 to T): it is still going.
//! - otherwise the robot has **stalled**, and its final configuration decides:
//!   - **arm**: the final shape has a protrusion of at least `arm_length` modules: a
//!     module with one face neighbour (a leaf) and the chain of modules behind it that
//!     have exactly two face neighbours, up to the first module with three or more (the
//!     body); a robot that is one chain (a path) is all protrusion;
//!   - **jam**: no such protrusion: a compact heap (or bumps of single modules) that
//!     stopped.
//!
//! A run **is stuck** when at least half of its evaluation episodes stalled; its class is
//! then `arm` or `jam`, whichever is more frequent among the stalled episodes (`arm` on a
//! tie), else `walk`.

use crate::render::{simulate, Trajectory};
use agent::AnyPolicy;
use shared::rng::{self, RngCore, Stream};
use std::collections::{HashMap, HashSet};
use world::{Lattice, Pos};

/// Tag of the streams that seed the evaluation episodes.
pub const EVAL_STREAM: u64 = 0xE7A1_0000;

/// What a run (or one evaluation episode) ended in.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Class {
    Walk,
    Arm,
    Jam,
}

impl Class {
    pub const fn name(self) -> &'static str {
        match self {
            Class::Walk => "walk",
            Class::Arm => "arm",
            Class::Jam => "jam",
        }
    }

    /// A local optimum (the robot stalled).
    pub const fn stuck(self) -> bool {
        !matches!(self, Class::Walk)
    }
}

/// The detector's parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DetectorRule {
    /// Evaluation episodes per run.
    pub episodes: u32,
    /// A robot still walks when it moved at least this far East (cells) over the second
    /// half of an episode.
    pub stall_cells: f64,
    /// A protrusion of at least this many modules is an arm.
    pub arm_length: usize,
}

impl Default for DetectorRule {
    fn default() -> Self {
        DetectorRule {
            episodes: 10,
            stall_cells: 1.0,
            arm_length: 2,
        }
    }
}

/// The longest protrusion of the shape `modules` (see the module doc): 0 when no module
/// has a single face neighbour.
pub fn longest_protrusion(modules: &[Pos]) -> usize {
    let set: HashSet<Pos> = modules.iter().copied().collect();
    let neighbours = |p: Pos| -> Vec<Pos> {
        [(0, 1), (1, 0), (0, -1), (-1, 0)]
            .iter()
            .map(|(dx, dy)| Pos::new(p.x + dx, p.y + dy))
            .filter(|q| set.contains(q))
            .collect()
    };
    let degree: HashMap<Pos, Vec<Pos>> = modules.iter().map(|&p| (p, neighbours(p))).collect();
    let mut best = 0;
    for (&leaf, n) in &degree {
        if n.len() != 1 {
            continue;
        }
        let (mut prev, mut cur, mut len) = (leaf, n[0], 1);
        let mut seen: HashSet<Pos> = HashSet::from([leaf]);
        loop {
            let d = &degree[&cur];
            if d.len() >= 3 || !seen.insert(cur) {
                break;
            }
            len += 1;
            match d.iter().find(|&&q| q != prev) {
                Some(&next) if d.len() == 2 => {
                    prev = cur;
                    cur = next;
                }
                _ => break, // the other end of a path
            }
        }
        best = best.max(len);
    }
    best
}

/// Classes one evaluation episode.
pub fn classify(tr: &Trajectory, rule: &DetectorRule) -> Class {
    let last = tr.frames.len().saturating_sub(1);
    let late = tr.displacement(last) - tr.displacement(last / 2);
    if late >= rule.stall_cells {
        Class::Walk
    } else if longest_protrusion(&tr.frames[last]) >= rule.arm_length {
        Class::Arm
    } else {
        Class::Jam
    }
}

/// The class of a run from the classes of its evaluation episodes.
pub fn run_class(episodes: &[Class]) -> Class {
    let arm = episodes.iter().filter(|c| **c == Class::Arm).count();
    let jam = episodes.iter().filter(|c| **c == Class::Jam).count();
    if 2 * (arm + jam) < episodes.len() || episodes.is_empty() {
        Class::Walk
    } else if arm >= jam {
        Class::Arm
    } else {
        Class::Jam
    }
}

/// What the detector found on a run.
#[derive(Clone, Debug, PartialEq)]
pub struct Verdict {
    pub class: Class,
    /// Evaluation episodes in each class.
    pub walk: u32,
    pub arm: u32,
    pub jam: u32,
    /// Mean reward of the evaluation episodes.
    pub reward: f64,
    /// Share of the modules' observations in the evaluation episodes (each module on the
    /// lattice at the start of each round) that activate no feature of `moore2-144`.
    pub featureless: f64,
}

/// The seed of evaluation episode `k` of a run seeded with `seed`.
pub fn eval_seed(seed: u64, k: u32) -> u64 {
    rng::stream(seed, Stream::Aux(EVAL_STREAM + u64::from(k))).next_u64()
}

/// Runs the detector on `policy` from the robot `initial`, `steps` rounds per episode, at
/// temperature `beta`, for the run seeded with `seed`.
pub fn detect(
    policy: &AnyPolicy,
    initial: &Lattice,
    steps: u32,
    beta: f64,
    seed: u64,
    rule: &DetectorRule,
) -> Verdict {
    let seedset = agent::features::by_name("moore2-144");
    let none: HashSet<u32> = seedset
        .as_ref()
        .map(|s| agent::features::featureless(s).into_iter().collect())
        .unwrap_or_default();
    let mut classes = Vec::with_capacity(rule.episodes as usize);
    let (mut reward, mut seen, mut blank) = (0.0, 0u64, 0u64);
    for k in 0..rule.episodes {
        let tr = simulate(
            policy.clone(),
            initial.clone(),
            steps,
            eval_seed(seed, k),
            beta,
            "",
        );
        classes.push(classify(&tr, rule));
        reward += tr.displacement(tr.frames.len() - 1);
        if initial.obstacles().is_empty() {
            for f in &tr.frames[..tr.frames.len() - 1] {
                let l = Lattice::new(f.clone(), Vec::new());
                for id in 0..f.len() as u32 {
                    let o = l.observe(id, shared::ObservationModel::Moore2);
                    seen += 1;
                    blank += u64::from(none.contains(&o));
                }
            }
        }
    }
    let count = |c: Class| classes.iter().filter(|x| **x == c).count() as u32;
    Verdict {
        class: run_class(&classes),
        walk: count(Class::Walk),
        arm: count(Class::Arm),
        jam: count(Class::Jam),
        reward: reward / f64::from(rule.episodes.max(1)),
        featureless: if seen == 0 {
            f64::NAN
        } else {
            blank as f64 / seen as f64
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Module cells of a hand-drawn lattice (`#`; last line y = 0).
    fn shape(text: &str) -> Vec<Pos> {
        world::parse_lattice(text, "test")
            .expect("parses")
            .positions()
            .to_vec()
    }

    /// A trajectory that ends in `last`, with the centre of mass at `xs` over the rounds.
    fn trajectory(first: &str, last: &str) -> Trajectory {
        Trajectory {
            frames: vec![shape(first), shape(first), shape(last)],
            obstacles: Vec::new(),
            title: String::new(),
        }
    }

    #[test]
    fn protrusions_of_hand_made_shapes() {
        // A 3x2 block: no leaf.
        assert_eq!(longest_protrusion(&shape("###\n###\n")), 0);
        // A row of 6: the whole robot is one chain.
        assert_eq!(longest_protrusion(&shape("######\n")), 6);
        // An L: a top row of 4 and two modules hanging below its west end (one path).
        assert_eq!(longest_protrusion(&shape("####\n#...\n#...\n")), 6);
        // A block with an arm of 2 sticking out East.
        assert_eq!(longest_protrusion(&shape("##...\n####.\n")), 2);
        // ... and with single bumps (as in the jammed IGAPS run of the figure).
        assert_eq!(longest_protrusion(&shape("###\n##.\n#..\n")), 1);
        // A block with a bent arm of 3: up from the block, then East.
        assert_eq!(longest_protrusion(&shape("..##\n..#.\n###.\n###.\n")), 3);
        // A ring has no leaf.
        assert_eq!(longest_protrusion(&shape("###\n#.#\n###\n")), 0);
        assert_eq!(longest_protrusion(&shape("#\n")), 0);
    }

    #[test]
    fn episodes_are_classed_by_late_progress_then_shape() {
        let rule = DetectorRule::default();
        // Frames 0, 1, 2: the second half is frames 1 -> 2.
        let walked = trajectory("###\n###\n", "..###\n..###\n");
        assert_eq!(classify(&walked, &rule), Class::Walk);
        // Stalled in a shape with an arm of 2 (centre of mass moved 0.5 cell East).
        let arm = trajectory("###\n###\n", "##...\n####.\n");
        assert_eq!(classify(&arm, &rule), Class::Arm);
        // Stalled as a compact heap.
        let jam = trajectory("###\n###\n", "##\n##\n##\n");
        assert_eq!(classify(&jam, &rule), Class::Jam);
        // Moving West in the second half is not walking East.
        let back = trajectory("..###\n..###\n", "###..\n###..\n");
        assert_eq!(classify(&back, &rule), Class::Jam);
    }

    #[test]
    fn a_run_is_stuck_when_half_its_episodes_stall() {
        use Class::*;
        assert_eq!(run_class(&[Walk, Walk, Arm, Jam]), Arm);
        assert_eq!(run_class(&[Walk, Walk, Walk, Jam]), Walk);
        assert_eq!(run_class(&[Jam, Jam, Arm, Walk]), Jam);
        assert_eq!(run_class(&[]), Walk);
        assert!(Arm.stuck() && Jam.stuck() && !Walk.stuck());
    }

    #[test]
    fn the_hand_coded_policy_walks_and_a_frozen_policy_is_stuck() {
        let initial = Lattice::rectangle(6);
        let rule = DetectorRule {
            episodes: 4,
            ..DetectorRule::default()
        };
        let hand = AnyPolicy::Fixed(agent::handcoded::policy(shared::ObservationModel::Moore2));
        let v = detect(&hand, &initial, 50, 1.0, 3, &rule);
        assert_eq!((v.class, v.walk), (Class::Walk, 4));
        assert!(v.reward > 10.0, "{}", v.reward);
        // A policy that never moves: the compact block stalls at once (a jam).
        let still = AnyPolicy::Fixed(agent::policy::FixedPolicy::new(
            shared::ObservationModel::Moore2,
            9,
            vec![shared::Action::Nop.index() as u8; 256],
        ));
        let v = detect(&still, &initial, 50, 1.0, 3, &rule);
        assert_eq!((v.class, v.jam, v.reward), (Class::Jam, 4, 0.0));
        // Inside a 3x2 block every observation has a uniform side or corner.
        assert_eq!(v.featureless, 0.0);
    }
}
