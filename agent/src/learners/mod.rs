//! The learning algorithms a run can name (`algorithm` in `run.toml`, `--algorithm`).
//!
//! Each one is a [`LearnerKind`] in a file of its own and one line of [`of`]; the engine,
//! the swarm's agents, the experiments and the command line ask it, never the algorithm's
//! name, what to do: the policy a module starts from, the settings it fills in, whether
//! the robot grows stage by stage. What every learner shares (the sampler, the episode's
//! counters, the GAPS step of [`crate::Learner`]) is not repeated here. ARCHITECTURE.md,
//! "Where to make a change", shows how to add one.

use shared::config::Algorithm;

mod gaps;
mod igaps;
pub mod kind;
mod llgaps;

pub use kind::{robot_modules, InitError, LearnerKind};

/// The learner of `algorithm`: the one place where learners are listed.
pub fn of(algorithm: Algorithm) -> &'static dyn LearnerKind {
    match algorithm {
        Algorithm::Gaps => &gaps::Gaps,
        Algorithm::Igaps => &igaps::Igaps,
        Algorithm::Llgaps => &llgaps::Llgaps,
        Algorithm::Handcoded => &crate::handcoded::Handcoded,
        Algorithm::Reference => &crate::reference_gait::Reference,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared::config::RunConfig;

    /// Every algorithm has its learner, and the learner's policy has the run's shape.
    #[test]
    fn every_algorithm_has_a_learner_of_the_runs_shape() {
        for a in Algorithm::ALL {
            let mut cfg = RunConfig::default();
            cfg.algorithm = a;
            cfg.robot.modules = Some(6);
            let kind = of(a);
            kind.complete(&mut cfg);
            let p = kind.initial_policy(&cfg).expect("policy");
            assert_eq!(p.as_dyn().observation(), cfg.observation, "{}", a.name());
            assert_eq!(p.as_dyn().actions(), cfg.actions.count(), "{}", a.name());
            assert!(!kind.label().is_empty());
        }
        assert!(of(Algorithm::Igaps).staged());
        assert!(!of(Algorithm::Gaps).staged());
    }

    #[test]
    fn the_robots_size_comes_from_its_rectangle_or_its_lattice() {
        let mut cfg = RunConfig::default();
        cfg.robot.modules = Some(9);
        assert_eq!(robot_modules(&cfg), Some(9));
        cfg.robot.modules = None;
        cfg.robot.lattice = Some("..##\n.###\nX...\n".into());
        assert_eq!(robot_modules(&cfg), Some(5));
    }
}
