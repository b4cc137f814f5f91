//! What a learner is ([`LearnerKind`]) and why its starting policy cannot be had
//! ([`InitError`]); the learners are listed in [`super::of`].

use crate::AnyPolicy;
use shared::config::{RunConfig, DEFAULT_ALPHA};

/// Why a run's starting policy cannot be had.
#[derive(Debug, thiserror::Error)]
pub enum InitError {
    #[error("field `features`: unknown feature set {0:?} (known: {known})", known = crate::features::NAMES.join(", "))]
    UnknownFeatures(String),
    #[error("field `features`: feature set {set:?} is for {set_obs} observations, the run uses {run_obs}")]
    FeatureMismatch {
        set: String,
        set_obs: &'static str,
        run_obs: &'static str,
    },
    #[error("field `features`: feature set {set:?} has {set_actions} actions, the run's action set has {run_actions}")]
    ActionMismatch {
        set: String,
        set_actions: usize,
        run_actions: usize,
    },
    #[error("field `observation`: the hand-coded policy needs Moore observations")]
    HandcodedNeedsMoore,
    #[error("field `{field}`: the reference gait is a table of the 256 Moore-2 observations and the nine standard actions")]
    ReferenceNeedsMoore2 { field: &'static str },
    #[error("field `robot`: the reference gait needs the robot's size (a rectangle's `modules` or a lattice)")]
    ReferenceNeedsSize,
}

/// What a learning algorithm (or a fixed policy) decides.
pub trait LearnerKind: Sync {
    /// Its name in reports and plots.
    fn label(&self) -> &'static str;

    /// Fills in the settings the run left unset that this learner needs (LLGAPS: its
    /// feature set), before the configuration is checked.
    fn complete(&self, _cfg: &mut RunConfig) {}

    /// The learning rate of a run that gives none.
    fn default_alpha(&self, _cfg: &RunConfig) -> f64 {
        DEFAULT_ALPHA
    }

    /// The policy every module of a run of `cfg` starts from.
    fn initial_policy(&self, cfg: &RunConfig) -> Result<AnyPolicy, InitError>;

    /// Whether the robot grows stage by stage (IGAPS: `cfg.igaps` gives the stages).
    fn staged(&self) -> bool {
        false
    }

    /// Its cost per module-step relative to a table's (how experiments share out runs).
    fn relative_cost(&self) -> f64 {
        1.0
    }
}

/// The number of modules of a run's robot as its configuration gives it (a rectangle's
/// size, or the modules `#` of its lattice text), for learners whose policy depends on it.
pub fn robot_modules(cfg: &RunConfig) -> Option<u32> {
    cfg.robot.modules.or_else(|| {
        let text = cfg.robot.lattice.as_deref()?;
        Some(text.chars().filter(|&c| c == '#').count() as u32)
    })
}
