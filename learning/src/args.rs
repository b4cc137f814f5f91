//! Command-line options of a run, turned into a [`RunConfig`].

use anyhow::{bail, Context, Result};
use clap::Args;
use shared::config::{
    AgreementShare, Algorithm, AsyncSpec, BetaSchedule, BetaShape, Execution, IgapsSchedule,
    Learning, RobotSpec, RunConfig, StagePlacement,
};
use shared::ObservationModel;
use std::path::PathBuf;

/// The options that define a run (shared by `train` and `swarm`).
#[derive(Args, Clone, Debug)]
pub struct RunArgs {
    /// Start from this configuration (a `run.toml` of an earlier run); the other options
    /// given override its fields.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Learning algorithm, or a fixed policy (the hand-coded one, the reference gait).
    #[arg(long, value_enum)]
    pub algorithm: Option<Algorithm>,
    /// Number of modules, laid out as a compact rectangle (3x2 for 6).
    #[arg(long, conflicts_with = "lattice")]
    pub modules: Option<u32>,
    /// Initial configuration (and terrain) as a lattice file: `#` module, `X` obstacle,
    /// `.` empty, last line is y = 0.
    #[arg(long, value_name = "FILE")]
    pub lattice: Option<PathBuf>,
    /// Number of episodes (IGAPS: over all stages).
    #[arg(long)]
    pub episodes: Option<u32>,
    /// Timesteps (rounds) per episode.
    #[arg(long)]
    pub steps: Option<u32>,
    /// Seed of every random stream of the run.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Learning rate.
    #[arg(long)]
    pub alpha: Option<f64>,
    /// Temperature (inverse): pi ~ exp(beta * theta).
    #[arg(long)]
    pub beta: Option<f64>,
    /// Final temperature: beta goes from --beta to this over the episodes.
    #[arg(long)]
    pub beta_final: Option<f64>,
    /// How beta goes to --beta-final: linearly, or exponentially (the same factor every
    /// episode).
    #[arg(long, value_enum)]
    pub beta_shape: Option<BetaShape>,
    /// Pooled (counters summed, one update for all), independent learning, or learning by
    /// agreement between face neighbours (no centre).
    #[arg(long, value_enum)]
    pub learning: Option<Learning>,
    /// Learning by agreement: synchronous agreement rounds at each episode's end
    /// (default 10).
    #[arg(long)]
    pub agreement_rounds: Option<u32>,
    /// Learning by agreement: agree on the reward only, or on the reward and the counters
    /// (experience, the default).
    #[arg(long, value_enum)]
    pub agreement_share: Option<AgreementShare>,
    /// Observation model (default moore2; moore3 when the lattice has obstacles).
    #[arg(long, value_enum)]
    pub observation: Option<ObservationModel>,
    /// Action set: the standard nine, or the asynchronous eleven (the seeds' 11 actions).
    #[arg(long, value_enum)]
    pub actions: Option<shared::ActionSet>,
    /// LLGAPS feature set (moore2-144, moore3-288, vonneumann-220, indicators-moore2, ...).
    #[arg(long)]
    pub features: Option<String>,
    /// Synchronous rounds or asynchronous clocks.
    #[arg(long, value_enum)]
    pub execution: Option<Execution>,
    /// IGAPS stage sizes, comma separated (default: 2, 4, ... up to the target).
    #[arg(long, value_delimiter = ',')]
    pub igaps_sizes: Option<Vec<u32>>,
    /// IGAPS: a stage starts from this share of the previous stage's parameters (1: all).
    #[arg(long)]
    pub igaps_carry: Option<f64>,
    /// IGAPS: which modules make up a stage's robot.
    #[arg(long, value_enum)]
    pub igaps_placement: Option<StagePlacement>,
    /// IGAPS: start beta's schedule again at each stage (over that stage's most episodes).
    #[arg(long)]
    pub igaps_restart_temperature: bool,
    /// The displacement each module learns from: the robot's (the seeds'), the module's
    /// own, or its neighbourhood's (in-process runs only).
    #[arg(long, value_enum)]
    pub reward_signal: Option<shared::config::RewardSignal>,
    /// Subtract a running mean of the reward, updated by this step each episode (0: none;
    /// 0.01 made GAPS learn at 70 modules, docs/RESULTS.md).
    #[arg(long)]
    pub reward_baseline: Option<f64>,
}

impl RunArgs {
    /// The configuration these options describe.
    pub fn to_config(&self) -> Result<RunConfig> {
        let mut c = match &self.config {
            Some(p) => RunConfig::load(p)
                .with_context(|| format!("loading configuration {}", p.display()))?,
            None => RunConfig::default(),
        };
        if let Some(a) = self.algorithm {
            c.algorithm = a;
        }
        let mut lattice_has_obstacles = false;
        if let Some(n) = self.modules {
            c.robot = RobotSpec {
                modules: Some(n),
                lattice: None,
                lattice_file: None,
            };
        }
        if let Some(p) = &self.lattice {
            let text = std::fs::read_to_string(p)
                .with_context(|| format!("reading lattice file {}", p.display()))?;
            let l = world::parse_lattice(&text, &p.display().to_string())?;
            lattice_has_obstacles = !l.obstacles().is_empty();
            c.robot = RobotSpec {
                modules: None,
                lattice: Some(text),
                lattice_file: Some(p.display().to_string()),
            };
        }
        if let Some(v) = self.episodes {
            c.episodes = v;
        }
        if let Some(v) = self.steps {
            c.steps = v;
        }
        if let Some(v) = self.seed {
            c.seed = v;
        }
        if let Some(v) = self.alpha {
            c.alpha = v;
        }
        if let Some(v) = self.beta {
            c.beta = BetaSchedule::constant(v);
        }
        if let Some(v) = self.beta_final {
            c.beta.end = v;
        }
        if let Some(s) = self.beta_shape {
            c.beta.shape = s;
        }
        if let Some(l) = self.learning {
            c.learning = l;
        }
        if c.learning == Learning::Agreement {
            let mut a = c.agreement_spec();
            if let Some(k) = self.agreement_rounds {
                a.rounds = k;
            }
            if let Some(s) = self.agreement_share {
                a.share = s;
            }
            c.agreement = Some(a);
        } else {
            if self.agreement_rounds.is_some() || self.agreement_share.is_some() {
                anyhow::bail!("--agreement-rounds and --agreement-share need --learning agreement");
            }
            c.agreement = None;
        }
        match self.observation {
            Some(o) => c.observation = o,
            None if lattice_has_obstacles => c.observation = ObservationModel::Moore3,
            None => {}
        }
        if let Some(a) = self.actions {
            c.actions = a;
        }
        if let Some(f) = &self.features {
            c.features = Some(f.clone());
        }
        agent::learners::of(c.algorithm).complete(&mut c);
        // Per-algorithm defaults: without --alpha (and without a run.toml to start from),
        // the learner's (LLGAPS: its feature set's learning rate, the one the experiments
        // use).
        if self.alpha.is_none() && self.config.is_none() {
            c.alpha = default_alpha(&c);
        }
        if let Some(e) = self.execution {
            c.execution = e;
        }
        if c.execution == Execution::Async && c.async_spec.is_none() {
            c.async_spec = Some(AsyncSpec::default());
        }
        if agent::learners::of(c.algorithm).staged() {
            let target = world::format::initial_lattice(&c.robot)?.module_count() as u32;
            let sizes = match &self.igaps_sizes {
                Some(s) => s.clone(),
                None => c
                    .igaps
                    .as_ref()
                    .map(|s| s.sizes.clone())
                    .unwrap_or_else(|| default_stage_sizes(target)),
            };
            if sizes.last() != Some(&target) {
                bail!(
                    "--igaps-sizes: the last stage must be the target size {target}, got {sizes:?}"
                );
            }
            let default = default_igaps(c.episodes, sizes.clone());
            let mut s = IgapsSchedule {
                sizes,
                ..c.igaps.clone().unwrap_or(default)
            };
            if let Some(v) = self.igaps_carry {
                s.carry = v;
            }
            if let Some(p) = self.igaps_placement {
                s.placement = p;
            }
            if self.igaps_restart_temperature {
                s.restart_temperature = true;
            }
            c.igaps = Some(s);
        }
        if self.igaps_restart_temperature && c.igaps.is_none() {
            bail!("--igaps-restart-temperature needs --algorithm igaps");
        }
        if let Some(s) = self.reward_signal {
            c.reward.signal = s;
        }
        if let Some(b) = self.reward_baseline {
            c.reward.baseline = b;
        }
        c.validate()?;
        Ok(c)
    }
}

/// The learning rate a run of `c`'s algorithm takes by default: its learner's (the
/// table's for GAPS and IGAPS, the feature set's for LLGAPS).
pub fn default_alpha(c: &RunConfig) -> f64 {
    agent::learners::of(c.algorithm).default_alpha(c)
}

/// IGAPS's default stages: 2, 4, 6, ... (every 2 modules) up to the target.
pub fn default_stage_sizes(target: u32) -> Vec<u32> {
    let mut v: Vec<u32> = (1..).map(|k| 2 * k).take_while(|&s| s < target).collect();
    v.push(target);
    v
}

/// IGAPS's default stage rule (see docs/MODEL.md, "IGAPS stages").
pub fn default_igaps(episodes: u32, sizes: Vec<u32>) -> IgapsSchedule {
    let stages = sizes.len() as u32;
    let max_stage = (episodes / stages.max(1)).max(1);
    IgapsSchedule {
        sizes,
        max_stage_episodes: max_stage,
        min_stage_episodes: 100.min(max_stage),
        plateau_window: 100,
        plateau_tolerance: 0.05,
        carry: 1.0,
        restart_temperature: false,
        placement: Default::default(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_igaps_schedule_is_valid_for_many_stages() {
        for (episodes, target) in [(2000, 70), (50, 20), (1, 6), (10_000, 6)] {
            let s = default_igaps(episodes, default_stage_sizes(target));
            assert!(
                s.min_stage_episodes <= s.max_stage_episodes,
                "{episodes} {target}: {s:?}"
            );
            let mut c = RunConfig::default();
            c.igaps = Some(s);
            c.validate().expect("valid");
        }
    }

    fn args(v: &[&str]) -> RunArgs {
        #[derive(clap::Parser)]
        struct P {
            #[command(flatten)]
            run: RunArgs,
        }
        let mut all = vec!["x"];
        all.extend_from_slice(v);
        <P as clap::Parser>::parse_from(all).run
    }

    #[test]
    fn each_algorithm_has_its_own_default_alpha() {
        let c = args(&["--algorithm", "llgaps"])
            .to_config()
            .expect("config");
        assert_eq!(
            (c.alpha, c.features.as_deref()),
            (0.005, Some("moore2-144"))
        );
        let c = args(&["--algorithm", "llgaps", "--features", "vonneumann-220"]);
        assert_eq!(c.to_config().expect("config").alpha, 0.03);
        let c = args(&["--algorithm", "gaps"]).to_config().expect("config");
        assert_eq!(c.alpha, 0.03);
        let c = args(&["--algorithm", "llgaps", "--alpha", "0.02"]);
        assert_eq!(c.to_config().expect("config").alpha, 0.02);
        let c = args(&[
            "--algorithm",
            "igaps",
            "--igaps-carry",
            "0.5",
            "--igaps-placement",
            "top",
            "--beta",
            "1",
            "--beta-final",
            "10",
            "--beta-shape",
            "exponential",
        ])
        .to_config()
        .expect("config");
        let s = c.igaps.expect("schedule");
        assert_eq!((s.carry, s.placement), (0.5, StagePlacement::Top));
        assert_eq!(c.beta, BetaSchedule::exponential(1.0, 10.0));
    }
}
