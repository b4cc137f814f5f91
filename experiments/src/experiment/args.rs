//! The command line of `coordinator experiment`: which experiment, with what settings.

use clap::{Args, ValueEnum};
use std::path::PathBuf;

/// The experiments.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum ExperimentName {
    Fig2a,
    Fig2b,
    Large,
    Obstacles,
    /// Synchronous against asynchronous learning (issue 5).
    Async,
    /// Temperature schedules x GAPS, IGAPS, LLGAPS (both 144-feature sets), at 6 and 10
    /// modules: where do local optima appear, and how do the algorithms compare there?
    Regime,
    /// IGAPS's variants (stage sizes and budgets, the carried-over share, the placement of
    /// added modules) against GAPS at one temperature schedule.
    Igaps,
    /// LLGAPS's learning rate for a feature set (`--features`), 6 modules.
    Alpha,
    /// Learning without a centre (issue 15): pooled, independent, and learning by
    /// agreement at several K, sharing the reward only or the experience too.
    Agreement,
    /// What makes a large robot learn (issue 24): a reward baseline, local rewards, IGAPS
    /// with its temperature restarted per stage, agreement, against GAPS and the
    /// reference gait, at 6 to 70 modules.
    Remedies,
}

impl ExperimentName {
    pub const fn name(self) -> &'static str {
        match self {
            ExperimentName::Fig2a => "fig2a",
            ExperimentName::Fig2b => "fig2b",
            ExperimentName::Large => "large",
            ExperimentName::Obstacles => "obstacles",
            ExperimentName::Async => "async",
            ExperimentName::Regime => "regime",
            ExperimentName::Igaps => "igaps",
            ExperimentName::Alpha => "alpha",
            ExperimentName::Agreement => "agreement",
            ExperimentName::Remedies => "remedies",
        }
    }
}

/// Options of `coordinator experiment`.
#[derive(Args, Clone, Debug)]
pub struct ExperimentArgs {
    /// Which experiment.
    #[arg(value_enum)]
    pub name: ExperimentName,
    /// Independent runs per condition (default 10).
    #[arg(long)]
    pub runs: Option<usize>,
    /// Episodes per run (IGAPS: over all its stages); the default depends on the experiment.
    #[arg(long)]
    pub episodes: Option<u32>,
    /// Output directory (default runs/experiments/NAME).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Seed from which every run's seed is derived (1: the reported runs; the tuning
    /// runs of docs/RESULTS.md use 1000).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Parallel runs (default: the available cores).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Robot sizes, comma separated (fig2b, large, async, regime, igaps, alpha).
    #[arg(long, value_delimiter = ',')]
    pub modules: Option<Vec<u32>>,
    /// LLGAPS's learning rate (default: its feature set's, `agent::features::default_alpha`).
    #[arg(long)]
    pub llgaps_alpha: Option<f64>,
    /// Temperature schedules, comma separated: `const-B`, `lin-B0-B1` (linear from B0 to
    /// B1 over the run), `exp-B0-B1` (exponential). regime: the schedules compared
    /// (default: docs/RESULTS.md's eight); igaps and alpha: the first is used.
    #[arg(long, value_delimiter = ',')]
    pub schedules: Option<Vec<String>>,
    /// The alpha experiment: the feature set, and the learning rates tried.
    #[arg(long)]
    pub features: Option<String>,
    #[arg(long, value_delimiter = ',')]
    pub alphas: Option<Vec<f64>>,
    /// The common level of the time-to-level measure, as a share of the hand-coded
    /// policy's reward on the same robot (remedies: of the reference gait's) [default:
    /// 0.6; remedies 0.5].
    #[arg(long)]
    pub level: Option<f64>,
    /// Run every condition synchronously or asynchronously (the `async` experiment
    /// compares both and ignores this).
    #[arg(long, value_enum)]
    pub execution: Option<shared::config::Execution>,
    /// Do not run: read the runs already in --out (same settings) and write the CSVs and
    /// plots again.
    #[arg(long)]
    pub replot: bool,
    /// Replace the experiment outputs --out holds (removed first); without it an --out
    /// holding them is refused.
    #[arg(long, conflicts_with = "replot")]
    pub force: bool,
}

/// The settings an experiment runs with when not told otherwise.
#[derive(Clone, Debug, PartialEq)]
pub struct Defaults {
    pub runs: usize,
    pub episodes: u32,
    pub modules: Vec<u32>,
}

impl Defaults {
    pub fn of(name: ExperimentName) -> Defaults {
        let (episodes, modules) = match name {
            ExperimentName::Fig2a => (10_000, vec![6]),
            ExperimentName::Fig2b => (20_000, vec![4, 6, 8, 10, 12, 15, 20]),
            ExperimentName::Large => (20_000, vec![20, 70]),
            ExperimentName::Obstacles => (10_000, vec![]),
            ExperimentName::Async => (10_000, vec![6, 20]),
            ExperimentName::Regime | ExperimentName::Igaps => (6_000, vec![6, 10]),
            ExperimentName::Alpha => (6_000, vec![6]),
            ExperimentName::Agreement => (3_000, vec![6, 20]),
            ExperimentName::Remedies => (20_000, vec![6, 10, 20, 35, 70]),
        };
        Defaults {
            runs: 10,
            episodes,
            modules,
        }
    }
}
