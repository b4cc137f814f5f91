//! A run's configuration: everything needed to rerun it, saved as `run.toml`.

use serde::{Deserialize, Serialize};
use std::path::Path;

use crate::{ActionSet, ObservationModel};

/// The learning algorithm (or fixed policy) a run uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum Algorithm {
    /// GAPS with a lookup table (docs/MODEL.md, section 6).
    Gaps,
    /// Incremental GAPS: from 2 modules up to the target, stage by stage.
    Igaps,
    /// Log-linear GAPS over a feature set.
    Llgaps,
    /// The hand-coded eastward locomotion policy (no learning).
    Handcoded,
    /// The reference gait at the robot's size (no learning; `agent::reference_gait`).
    Reference,
}

impl Algorithm {
    pub const ALL: [Algorithm; 5] = [
        Algorithm::Gaps,
        Algorithm::Igaps,
        Algorithm::Llgaps,
        Algorithm::Handcoded,
        Algorithm::Reference,
    ];

    pub const fn name(self) -> &'static str {
        match self {
            Algorithm::Gaps => "gaps",
            Algorithm::Igaps => "igaps",
            Algorithm::Llgaps => "llgaps",
            Algorithm::Handcoded => "handcoded",
            Algorithm::Reference => "reference",
        }
    }
}

/// How modules share experience.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum Learning {
    /// All modules' counters are summed and every module applies the same update.
    Pooled,
    /// Each module updates its own parameters from its own counters.
    Independent,
    /// No centre: each module agrees with its face neighbours on the reward (and, sharing
    /// experience, on the counters) in a few synchronous rounds, then updates its own
    /// parameters from its own estimates (docs/MODEL.md, "Learning by agreement").
    Agreement,
}

impl Learning {
    /// Whether every module holds the same policy (pooled learning); otherwise each
    /// module has its own.
    pub fn shares_one_policy(self) -> bool {
        self == Learning::Pooled
    }
}

/// What modules agree on when they learn by agreement.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum AgreementShare {
    /// The reward only: each module updates from its own counters.
    Reward,
    /// The reward and the counters (scaled back to the pooled sum).
    #[default]
    Experience,
}

/// Learning by agreement: how many rounds, and on what.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AgreementSpec {
    /// Synchronous agreement rounds K at each episode's end.
    pub rounds: u32,
    pub share: AgreementShare,
}

impl Default for AgreementSpec {
    fn default() -> Self {
        AgreementSpec {
            rounds: 10,
            share: AgreementShare::Experience,
        }
    }
}

/// Synchronous rounds or asynchronous clocks (model.md section 4).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum Execution {
    Sync,
    Async,
}

/// The robot an episode starts from.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotSpec {
    /// A compact rectangle of this many modules (see `world::Lattice::rectangle`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub modules: Option<u32>,
    /// The initial lattice in the text format (`#` module, `X` obstacle, `.` empty).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lattice: Option<String>,
    /// Where the lattice text came from, for the record.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lattice_file: Option<String>,
}

/// The temperature beta over episodes: from `start` to `end` over the run (constant when
/// they are equal), linearly or exponentially (`shape`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BetaSchedule {
    pub start: f64,
    pub end: f64,
    /// How beta goes from `start` to `end` (linear when absent).
    #[serde(default, skip_serializing_if = "BetaShape::is_linear")]
    pub shape: BetaShape,
}

/// The shape of a temperature schedule.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum BetaShape {
    /// `start + (end - start) * f`, f = e / (episodes - 1).
    #[default]
    Linear,
    /// `start * (end / start)^f`: the same factor every episode (needs start > 0).
    Exponential,
}

impl BetaShape {
    pub fn is_linear(&self) -> bool {
        *self == BetaShape::Linear
    }
}

impl BetaSchedule {
    pub const fn constant(beta: f64) -> Self {
        BetaSchedule {
            start: beta,
            end: beta,
            shape: BetaShape::Linear,
        }
    }

    /// A linear schedule from `start` to `end`.
    pub const fn linear(start: f64, end: f64) -> Self {
        BetaSchedule {
            start,
            end,
            shape: BetaShape::Linear,
        }
    }

    /// An exponential schedule from `start` (> 0) to `end`.
    pub const fn exponential(start: f64, end: f64) -> Self {
        BetaSchedule {
            start,
            end,
            shape: BetaShape::Exponential,
        }
    }

    /// Beta in episode `e` (0-based) of `episodes`.
    pub fn at(&self, e: u32, episodes: u32) -> f64 {
        if episodes <= 1 || self.start == self.end {
            return self.start;
        }
        let f = f64::from(e.min(episodes - 1)) / f64::from(episodes - 1);
        match self.shape {
            BetaShape::Linear => self.start + (self.end - self.start) * f,
            BetaShape::Exponential => self.start * (self.end / self.start).powf(f),
        }
    }
}

/// Incremental learning's stage schedule.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IgapsSchedule {
    /// Module counts of the stages, ending with the target size.
    pub sizes: Vec<u32>,
    /// A stage ends after this many episodes at most ...
    pub max_stage_episodes: u32,
    /// ... or earlier, once it has run `min_stage_episodes` and its smoothed reward has not
    /// improved by more than `plateau_tolerance` (relative) over the last `plateau_window`.
    pub min_stage_episodes: u32,
    pub plateau_window: u32,
    pub plateau_tolerance: f64,
    /// A stage after the first starts from `carry` times the parameters the previous
    /// stage ended with (1, the default: all of them; 0: from theta = 0).
    #[serde(default = "one", skip_serializing_if = "is_one")]
    pub carry: f64,
    /// How a stage's robot is laid out (see `StagePlacement`).
    #[serde(default, skip_serializing_if = "StagePlacement::is_compact")]
    pub placement: StagePlacement,
    /// Whether beta's schedule starts again at each stage, over that stage's most episodes
    /// (false, the default: it runs once over the whole run, at the global episode).
    #[serde(default, skip_serializing_if = "is_false")]
    pub restart_temperature: bool,
}

fn is_false(v: &bool) -> bool {
    !*v
}

fn one() -> f64 {
    1.0
}

fn is_one(v: &f64) -> bool {
    *v == 1.0
}

/// Which modules make up an IGAPS stage's robot of k modules.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum StagePlacement {
    /// The compact rectangle of k modules (a lattice file: the first k modules of the
    /// target in breadth-first order); the default.
    #[default]
    Compact,
    /// The target's first k modules column by column from the West (x, then y): each
    /// stage adds modules at the front (East).
    Front,
    /// The target's last k modules in that order: each stage adds modules at the back
    /// (West).
    Back,
    /// The target's first k modules row by row from the bottom (y, then x): each stage
    /// adds modules on top.
    Top,
}

impl StagePlacement {
    pub fn is_compact(&self) -> bool {
        *self == StagePlacement::Compact
    }
}

impl IgapsSchedule {
    /// A schedule with today's stage rule (all parameters carried, compact stage robots).
    pub fn new(
        sizes: Vec<u32>,
        max_stage_episodes: u32,
        min_stage_episodes: u32,
        plateau_window: u32,
        plateau_tolerance: f64,
    ) -> IgapsSchedule {
        IgapsSchedule {
            sizes,
            max_stage_episodes,
            min_stage_episodes,
            plateau_window,
            plateau_tolerance,
            carry: 1.0,
            restart_temperature: false,
            placement: StagePlacement::Compact,
        }
    }
}

/// Asynchronous execution's clocks.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AsyncSpec {
    /// Mean time between a module's actions (arbitrary units in the engine, milliseconds
    /// in the swarm; 0 in the swarm means as fast as it can).
    pub period: f64,
    /// Relative jitter of the period in the swarm (0..1).
    pub jitter: f64,
    /// How long before its action a module's observation was taken (engine units).
    pub observation_delay: f64,
    /// Optional wall-clock limit of an episode in the swarm, milliseconds (0: none).
    pub episode_time_limit_ms: u64,
}

impl Default for AsyncSpec {
    fn default() -> Self {
        AsyncSpec {
            period: 1.0,
            jitter: 0.0,
            observation_delay: 0.5,
            episode_time_limit_ms: 0,
        }
    }
}

/// Everything that determines a run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunConfig {
    pub algorithm: Algorithm,
    pub robot: RobotSpec,
    pub episodes: u32,
    pub steps: u32,
    pub seed: u64,
    pub alpha: f64,
    pub beta: BetaSchedule,
    pub learning: Learning,
    pub observation: ObservationModel,
    /// The actions modules choose among (the nine, or the asynchronous eleven).
    #[serde(default)]
    pub actions: ActionSet,
    pub execution: Execution,
    /// Feature set of LLGAPS (by name, see `agent::features`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub features: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub igaps: Option<IgapsSchedule>,
    #[serde(default, rename = "async", skip_serializing_if = "Option::is_none")]
    pub async_spec: Option<AsyncSpec>,
    /// Learning by agreement's rounds and what is shared (with `learning = "agreement"`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub agreement: Option<AgreementSpec>,
    /// The reward each module learns from (default: the robot's, no baseline; a run.toml
    /// without `[reward]` is such a run).
    #[serde(default, skip_serializing_if = "RewardSpec::is_default")]
    pub reward: RewardSpec,
}

/// Which displacement a module's update is scaled by (docs/MODEL.md, "Local rewards and
/// a reward baseline").
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum RewardSignal {
    /// The robot's: the eastward displacement of its centre of mass (the seeds' reward).
    #[default]
    Robot,
    /// The module's own eastward displacement over the episode.
    Own,
    /// The mean displacement of the module and its face neighbours in the final lattice.
    Neighbourhood,
}

impl RewardSignal {
    pub const fn name(self) -> &'static str {
        match self {
            RewardSignal::Robot => "robot",
            RewardSignal::Own => "own",
            RewardSignal::Neighbourhood => "neighbourhood",
        }
    }
}

/// The reward a module learns from: its signal, and a running-mean baseline subtracted
/// from it.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RewardSpec {
    #[serde(default)]
    pub signal: RewardSignal,
    /// The baseline's step: after each episode `b += baseline * (R - b)` (from b = 0),
    /// and the update uses `R - b` with the b from before the episode. 0: no baseline.
    #[serde(default)]
    pub baseline: f64,
}

impl RewardSpec {
    pub fn is_default(&self) -> bool {
        *self == RewardSpec::default()
    }
}

/// Defaults chosen from the sweep in docs/MODEL.md ("Default alpha and beta").
pub const DEFAULT_ALPHA: f64 = 0.03;
pub const DEFAULT_BETA: f64 = 0.5;
pub const DEFAULT_STEPS: u32 = 50;

impl Default for RunConfig {
    fn default() -> Self {
        RunConfig {
            algorithm: Algorithm::Gaps,
            robot: RobotSpec {
                modules: Some(6),
                lattice: None,
                lattice_file: None,
            },
            episodes: 3000,
            steps: DEFAULT_STEPS,
            seed: 1,
            alpha: DEFAULT_ALPHA,
            beta: BetaSchedule::constant(DEFAULT_BETA),
            learning: Learning::Pooled,
            observation: ObservationModel::Moore2,
            actions: ActionSet::Standard,
            execution: Execution::Sync,
            features: None,
            igaps: None,
            async_spec: None,
            agreement: None,
            reward: RewardSpec::default(),
        }
    }
}

/// A configuration that cannot be used, naming the field at fault.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("{path}: cannot read: {source}")]
    Read {
        path: String,
        source: std::io::Error,
    },
    #[error("{path}: {message}")]
    Parse { path: String, message: String },
    #[error("field `{field}`: {message}")]
    Invalid {
        field: &'static str,
        message: String,
    },
}

fn invalid(field: &'static str, message: impl Into<String>) -> ConfigError {
    ConfigError::Invalid {
        field,
        message: message.into(),
    }
}

impl RunConfig {
    /// Checks every field's range; the error names the field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        match (&self.robot.modules, &self.robot.lattice) {
            (Some(_), Some(_)) => {
                return Err(invalid(
                    "robot",
                    "give either `modules` or `lattice`, not both",
                ))
            }
            (None, None) => return Err(invalid("robot", "give `modules` or `lattice`")),
            (Some(n), None) if *n == 0 || *n > 1_000_000 => {
                return Err(invalid(
                    "robot.modules",
                    format!("{n} is not in 1..=1000000"),
                ))
            }
            _ => {}
        }
        if self.episodes == 0 {
            return Err(invalid("episodes", "must be at least 1"));
        }
        if self.steps == 0 || self.steps > 100_000 {
            return Err(invalid(
                "steps",
                format!("{} is not in 1..=100000", self.steps),
            ));
        }
        if !self.alpha.is_finite() || self.alpha < 0.0 {
            return Err(invalid(
                "alpha",
                format!("{} is not a finite number >= 0", self.alpha),
            ));
        }
        for (f, b) in [("beta.start", self.beta.start), ("beta.end", self.beta.end)] {
            if !b.is_finite() || b < 0.0 {
                return Err(invalid(f, format!("{b} is not a finite number >= 0")));
            }
        }
        if self.beta.shape == BetaShape::Exponential && self.beta.start <= 0.0 {
            return Err(invalid(
                "beta.start",
                "an exponential schedule needs a start above 0",
            ));
        }
        if self.algorithm == Algorithm::Handcoded
            && self.observation == ObservationModel::VonNeumann
        {
            return Err(invalid(
                "observation",
                "the hand-coded policy needs a Moore observation",
            ));
        }
        if self.actions == ActionSet::Async11 && self.algorithm == Algorithm::Handcoded {
            return Err(invalid(
                "actions",
                "the hand-coded policy uses the standard nine actions",
            ));
        }
        let b = self.reward.baseline;
        if !b.is_finite() || !(0.0..=1.0).contains(&b) {
            return Err(invalid(
                "reward.baseline",
                format!("{b} is not a step in [0, 1]"),
            ));
        }
        if self.learning == Learning::Agreement && !self.reward.is_default() {
            return Err(invalid(
                "reward",
                "learning by agreement agrees on the robot's reward from the modules' own \
                 displacements: it takes no other signal or baseline",
            ));
        }
        if let Some(s) = &self.igaps {
            if s.sizes.is_empty() || s.sizes.windows(2).any(|w| w[0] >= w[1]) || s.sizes[0] == 0 {
                return Err(invalid(
                    "igaps.sizes",
                    "must be non-empty, positive and increasing",
                ));
            }
            if s.max_stage_episodes == 0 || s.min_stage_episodes > s.max_stage_episodes {
                return Err(invalid(
                    "igaps.max_stage_episodes",
                    "must be >= 1 and >= min_stage_episodes",
                ));
            }
            if s.plateau_window == 0 {
                return Err(invalid("igaps.plateau_window", "must be >= 1"));
            }
            if !(0.0..=1.0).contains(&s.carry) {
                return Err(invalid("igaps.carry", "must be in 0..=1"));
            }
        }
        if let Some(a) = &self.agreement {
            if self.learning != Learning::Agreement {
                return Err(invalid("agreement", "is for learning = \"agreement\" only"));
            }
            if a.rounds > 100_000 {
                return Err(invalid(
                    "agreement.rounds",
                    format!("{} is not in 0..=100000", a.rounds),
                ));
            }
        }
        if let Some(a) = &self.async_spec {
            if !(a.period.is_finite() && a.period >= 0.0) {
                return Err(invalid("async.period", "must be a finite number >= 0"));
            }
            if !(0.0..=1.0).contains(&a.jitter) {
                return Err(invalid("async.jitter", "must be in 0..=1"));
            }
            if !(a.observation_delay.is_finite() && a.observation_delay >= 0.0) {
                return Err(invalid(
                    "async.observation_delay",
                    "must be a finite number >= 0",
                ));
            }
        }
        Ok(())
    }

    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).unwrap_or_else(|e| format!("# cannot serialize: {e}\n"))
    }

    pub fn from_toml(text: &str, path: &str) -> Result<RunConfig, ConfigError> {
        let cfg: RunConfig = toml::from_str(text).map_err(|e| ConfigError::Parse {
            path: path.to_string(),
            message: e.to_string(),
        })?;
        cfg.validate()?;
        Ok(cfg)
    }

    pub fn load(path: &Path) -> Result<RunConfig, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: path.display().to_string(),
            source,
        })?;
        Self::from_toml(&text, &path.display().to_string())
    }

    /// The asynchronous clocks in force (the defaults when none were given).
    pub fn async_clocks(&self) -> AsyncSpec {
        self.async_spec.unwrap_or_default()
    }

    /// Learning by agreement's settings (the defaults when `agreement` is not given).
    pub fn agreement_spec(&self) -> AgreementSpec {
        self.agreement.unwrap_or_default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn toml_round_trip() {
        let mut c = RunConfig {
            igaps: Some(IgapsSchedule::new(vec![2, 4, 6], 100, 10, 20, 0.05)),
            ..RunConfig::default()
        };
        let t = c.to_toml();
        // Today's stage rule and a linear schedule write no new fields (older run.toml
        // files read the same).
        assert!(!t.contains("carry") && !t.contains("placement") && !t.contains("shape"));
        let back = RunConfig::from_toml(&t, "run.toml").expect("parses");
        assert_eq!(back, c);
        let mut s = c.igaps.clone().expect("set");
        s.carry = 0.5;
        s.placement = StagePlacement::Top;
        c.igaps = Some(s);
        c.beta = BetaSchedule::exponential(1.0, 10.0);
        let t = c.to_toml();
        assert!(
            t.contains("carry = 0.5") && t.contains("placement = \"top\""),
            "{t}"
        );
        assert_eq!(RunConfig::from_toml(&t, "run.toml").expect("parses"), c);
    }

    #[test]
    fn unknown_field_is_named() {
        let t = RunConfig::default().to_toml() + "\nbogus = 3\n";
        let e = RunConfig::from_toml(&t, "x.toml").unwrap_err().to_string();
        assert!(e.contains("x.toml") && e.contains("bogus"), "{e}");
    }

    #[test]
    fn out_of_range_is_named() {
        let mut c = RunConfig::default();
        c.steps = 0;
        assert!(c.validate().unwrap_err().to_string().contains("`steps`"));
        let mut c = RunConfig::default();
        c.alpha = f64::NAN;
        assert!(c.validate().unwrap_err().to_string().contains("`alpha`"));
    }

    #[test]
    fn beta_schedule_is_linear() {
        let b = BetaSchedule::linear(1.0, 3.0);
        assert_eq!(b.at(0, 5), 1.0);
        assert_eq!(b.at(4, 5), 3.0);
        assert_eq!(b.at(2, 5), 2.0);
        assert_eq!(BetaSchedule::constant(2.0).at(7, 10), 2.0);
        // Exponential: the same factor per episode, sqrt(10) half way.
        let e = BetaSchedule::exponential(1.0, 10.0);
        assert_eq!(e.at(0, 3), 1.0);
        assert!((e.at(1, 3) - 10f64.sqrt()).abs() < 1e-12);
        assert!((e.at(2, 3) - 10.0).abs() < 1e-12);
        let c = RunConfig {
            beta: BetaSchedule::exponential(0.0, 2.0),
            ..RunConfig::default()
        };
        assert!(c.validate().unwrap_err().to_string().contains("beta.start"));
    }
}
