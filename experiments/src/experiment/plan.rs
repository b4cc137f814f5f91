//! An experiment's plan: its conditions (an algorithm on a robot with its settings), the
//! references measured beside them, and the rules the analysis applies.

use crate::convergence::ConvergenceRule;
use crate::optimum::DetectorRule;
use anyhow::{bail, Context, Result};
use shared::config::{
    Algorithm, BetaSchedule, BetaShape, IgapsSchedule, RobotSpec, RunConfig, StagePlacement,
};
use shared::ObservationModel;

use super::args::ExperimentName;

/// The terrains of the `obstacles` experiment (files under `world/terrains/`).
pub const TERRAINS: &[(&str, &str)] = &[
    ("steps", include_str!("../../../world/terrains/steps.txt")),
    ("wall", include_str!("../../../world/terrains/wall.txt")),
];

/// Episodes over which the hand-coded policy's reward is averaged.
pub const BASELINE_EPISODES: u32 = 1000;

/// The temperature schedules of `experiment regime` (docs/RESULTS.md): five constant
/// betas, and linear and exponential rises to a high beta.
pub const REGIME_SCHEDULES: &[&str] = &[
    "const-0.5",
    "const-1",
    "const-2",
    "const-4",
    "const-8",
    "lin-0.5-5",
    "exp-0.5-5",
    "lin-1-10",
    "exp-1-10",
    "lin-2-20",
];

/// The schedule `experiment igaps` and `experiment alpha` use unless told: the regime
/// where GAPS is stuck about half the time at 6 modules on the tuning seeds
/// (docs/RESULTS.md, "The regime"; at 10 modules it is `lin-0.5-5`).
pub const REGIME: &str = "lin-2-20";

/// Labels of the two references.
pub const HANDCODED: &str = "hand-coded";
pub const RANDOM: &str = "random policy";

/// One condition: an algorithm on a robot.
#[derive(Clone, Debug)]
pub struct Condition {
    /// Directory name, e.g. `gaps-6`.
    pub key: String,
    /// Legend label, e.g. `GAPS`.
    pub label: String,
    /// The robot (and setting) it belongs to: plots and tests compare conditions of one
    /// group.
    pub group: String,
    /// Number of modules of the robot.
    pub modules: u32,
    /// The configuration of its runs (the seed is set per run).
    pub cfg: RunConfig,
    /// A reference without learning (the hand-coded policy, or the untrained random
    /// policy): one run of [`BASELINE_EPISODES`], its mean reward is what counts.
    pub baseline: bool,
}

/// An experiment's conditions and settings.
#[derive(Clone, Debug)]
pub struct Plan {
    pub name: ExperimentName,
    pub runs: usize,
    pub episodes: u32,
    pub seed: u64,
    pub conditions: Vec<Condition>,
    /// The hand-coded and the random policy on each group's robot.
    pub baselines: Vec<Condition>,
    pub rule: ConvergenceRule,
    pub detector: DetectorRule,
    /// The common level of the time-to-level measure: this share of the reward of the
    /// baseline labelled `level_of` (the hand-coded policy, or the reference gait) on the
    /// group's robot.
    pub level: f64,
    pub level_of: String,
    /// Tests compare every condition of a group with the one of this label (`None`: every
    /// pair of the group).
    pub reference: Option<String>,
}

/// What else a plan needs besides its name and size.
#[derive(Clone, Debug, Default)]
pub struct PlanOptions {
    /// Temperature schedules (regime: all; igaps, alpha: the first).
    pub schedules: Vec<String>,
    /// The alpha experiment's feature set and learning rates.
    pub features: Option<String>,
    pub alphas: Vec<f64>,
}

/// A temperature schedule by name: `const-B`, `lin-B0-B1` or `exp-B0-B1`.
pub fn parse_schedule(s: &str) -> Result<BetaSchedule> {
    let num = |t: &str| -> Result<f64> {
        let v: f64 = t
            .parse()
            .with_context(|| format!("schedule {s:?}: {t:?} is not a number"))?;
        if !v.is_finite() || v < 0.0 {
            bail!("schedule {s:?}: {t:?} is not a finite number >= 0");
        }
        Ok(v)
    };
    let parts: Vec<&str> = s.split('-').collect();
    let b = match parts.as_slice() {
        ["const", b] => BetaSchedule::constant(num(b)?),
        ["lin", a, b] => BetaSchedule::linear(num(a)?, num(b)?),
        ["exp", a, b] if num(a)? > 0.0 => BetaSchedule::exponential(num(a)?, num(b)?),
        _ => bail!("schedule {s:?}: expected const-B, lin-B0-B1 or exp-B0-B1 (exp needs B0 > 0)"),
    };
    Ok(b)
}

/// The name of a schedule, as [`parse_schedule`] reads it.
pub fn schedule_name(b: &BetaSchedule) -> String {
    if b.start == b.end {
        return format!("const-{}", b.start);
    }
    let shape = match b.shape {
        BetaShape::Linear => "lin",
        BetaShape::Exponential => "exp",
    };
    format!("{shape}-{}-{}", b.start, b.end)
}

/// IGAPS's schedule in the experiments: stages of 2, 4, 6, ... modules (every 2) up to
/// the target when it has at most 10 modules, else 2, 4, 8, 16, ... (doubling) up to it;
/// each early stage ends on a plateau (window 100, tolerance 5 %, at least 200 episodes)
/// or after 10 % of the run's episodes, whichever comes first. See docs/RESULTS.md.
pub fn experiment_igaps(target: u32, episodes: u32) -> IgapsSchedule {
    let sizes = if target <= 10 {
        learning::args::default_stage_sizes(target)
    } else {
        let mut v: Vec<u32> = std::iter::successors(Some(2u32), |s| Some(s * 2))
            .take_while(|&s| s < target)
            .collect();
        v.push(target);
        v
    };
    let max = (episodes / 10).max(1);
    IgapsSchedule::new(sizes, max, 200.min(max), 100, 0.05)
}

/// A run configuration of the experiments: the algorithm's defaults (LLGAPS: its feature
/// set's, with the set's learning rate; `learning::args::default_alpha`).
pub fn base(
    algorithm: Algorithm,
    robot: RobotSpec,
    observation: ObservationModel,
    episodes: u32,
) -> RunConfig {
    let mut c = RunConfig {
        algorithm,
        robot,
        observation,
        episodes,
        ..RunConfig::default()
    };
    agent::learners::of(algorithm).complete(&mut c);
    c.alpha = learning::args::default_alpha(&c);
    c
}

/// An LLGAPS configuration with feature set `features` and its learning rate.
pub(super) fn llgaps_with(features: &str, robot: RobotSpec, episodes: u32) -> RunConfig {
    let mut c = base(Algorithm::Llgaps, robot, ObservationModel::Moore2, episodes);
    c.features = Some(features.to_string());
    c.alpha = learning::args::default_alpha(&c);
    c
}

pub fn modules_spec(n: u32) -> RobotSpec {
    RobotSpec {
        modules: Some(n),
        lattice: None,
        lattice_file: None,
    }
}

pub(super) fn condition(
    key: String,
    label: &str,
    group: &str,
    modules: u32,
    cfg: RunConfig,
) -> Condition {
    Condition {
        key,
        label: label.to_string(),
        group: group.to_string(),
        modules,
        cfg,
        baseline: false,
    }
}

/// The two references of a robot: the hand-coded policy and the untrained random policy
/// (GAPS with alpha = 0: theta stays 0, the uniform policy).
pub(super) fn baselines_for(
    tag: &str,
    group: &str,
    modules: u32,
    robot: RobotSpec,
    obs: ObservationModel,
) -> [Condition; 2] {
    let mut random = base(Algorithm::Gaps, robot.clone(), obs, BASELINE_EPISODES);
    random.alpha = 0.0;
    [
        Condition {
            baseline: true,
            ..condition(
                format!("handcoded-{tag}"),
                HANDCODED,
                group,
                modules,
                base(Algorithm::Handcoded, robot, obs, BASELINE_EPISODES),
            )
        },
        Condition {
            baseline: true,
            ..condition(format!("random-{tag}"), RANDOM, group, modules, random)
        },
    ]
}

/// The IGAPS variants of `experiment igaps` on a target of `n` modules: (key, label,
/// schedule). The first is the experiments' default rule.
pub fn igaps_variants(n: u32, episodes: u32) -> Vec<(&'static str, &'static str, IgapsSchedule)> {
    let d = experiment_igaps(n, episodes);
    let with = |f: &dyn Fn(&mut IgapsSchedule)| {
        let mut s = d.clone();
        f(&mut s);
        s
    };
    let budget = |share: u32| {
        move |s: &mut IgapsSchedule| {
            s.max_stage_episodes = (episodes * share / 1000).max(1);
            s.min_stage_episodes = s.min_stage_episodes.min(s.max_stage_episodes);
        }
    };
    let from4: Vec<u32> = d.sizes.iter().copied().filter(|&s| s >= 4).collect();
    let to8: Vec<u32> = d
        .sizes
        .iter()
        .copied()
        .filter(|&s| s <= 8 || s == n)
        .collect();
    vec![
        (
            "igaps",
            "IGAPS (stages every 2, 10 %, carry 1, compact)",
            d.clone(),
        ),
        ("carry50", "IGAPS carry 0.5", with(&|s| s.carry = 0.5)),
        (
            "carry0",
            "IGAPS carry 0 (each stage from theta = 0)",
            with(&|s| s.carry = 0.0),
        ),
        (
            "from4",
            "IGAPS stages from 4 modules",
            with(&|s| s.sizes = from4.clone()),
        ),
        (
            "two",
            "IGAPS stages 2 then the target",
            with(&|s| s.sizes = vec![2, n]),
        ),
        (
            "upto8",
            "IGAPS stages up to 8 then the target",
            with(&|s| s.sizes = to8.clone()),
        ),
        ("short", "IGAPS stages of at most 2.5 %", with(&budget(25))),
        ("long", "IGAPS stages of at most 25 %", with(&budget(250))),
        (
            "front",
            "IGAPS added modules at the front",
            with(&|s| s.placement = StagePlacement::Front),
        ),
        (
            "back",
            "IGAPS added modules at the back",
            with(&|s| s.placement = StagePlacement::Back),
        ),
        (
            "top",
            "IGAPS added modules on top",
            with(&|s| s.placement = StagePlacement::Top),
        ),
        (
            "train",
            "IGAPS with train's default stage rule",
            learning::args::default_igaps(episodes, d.sizes.clone()),
        ),
    ]
}

impl Plan {
    /// The references (hand-coded, random) of a condition's robot: baselines whose group
    /// the condition's group starts with (regime groups add the schedule to the robot).
    pub fn baseline_group_of(&self, group: &str) -> Option<&str> {
        self.baselines
            .iter()
            .map(|b| b.group.as_str())
            .filter(|g| group == *g || group.starts_with(&format!("{g},")))
            .max_by_key(|g| g.len())
    }
}
