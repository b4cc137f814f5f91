//! The numbers of a finished experiment: per run (convergence, time to the common level,
//! the detector's verdict) and per condition (means with standard errors and bootstrap
//! intervals, Kaplan-Meier medians, stuck counts).

use super::plan::{Plan, RANDOM};
use super::pool::RunOutcome;
use super::resample::bootstrap_mean_ci;
use super::stats;
use super::survival::{kaplan_meier, Obs};
use crate::convergence::{moving_average, time_to_level, Convergence};
use crate::plot::Band;

/// Mean and standard error across runs of each run's smoothed curve (smoothed over its
/// target-robot part only), every `stride` episodes, from the first episode at which
/// every run is on the target robot.
pub fn band(label: &str, runs: &[RunOutcome], window: usize, stride: usize) -> Band {
    let start = runs.iter().map(|r| r.target_from).max().unwrap_or(0);
    let smoothed: Vec<Vec<f64>> = runs
        .iter()
        .map(|r| {
            let mut v = vec![f64::NAN; r.target_from.min(r.rewards.len())];
            v.extend(moving_average(
                &r.rewards[r.target_from.min(r.rewards.len())..],
                window,
            ));
            v
        })
        .collect();
    let len = smoothed.iter().map(Vec::len).min().unwrap_or(0);
    let stride = stride.max(1);
    let mut b = Band {
        label: label.to_string(),
        x: Vec::new(),
        mean: Vec::new(),
        se: Vec::new(),
    };
    let mut i = start;
    while i < len {
        let col: Vec<f64> = smoothed.iter().map(|s| s[i]).collect();
        b.x.push((i + 1) as f64);
        b.mean.push(stats::mean(&col));
        b.se.push(stats::std_error(&col));
        i = if i + 1 == len {
            len
        } else {
            (i + stride).min(len - 1)
        };
    }
    b
}

/// A reference policy's mean reward on a robot.
#[derive(Clone, Debug, PartialEq)]
pub struct Reference {
    pub key: String,
    pub label: String,
    pub group: String,
    pub modules: u32,
    pub episodes: usize,
    pub mean: f64,
    pub se: f64,
}

/// Per-condition numbers.
#[derive(Clone, Debug)]
pub struct ConditionSummary {
    pub key: String,
    pub label: String,
    pub group: String,
    pub modules: u32,
    pub runs: usize,
    pub final_mean: f64,
    pub final_se: f64,
    pub conv_mean: f64,
    pub conv_se: f64,
    pub conv_median: f64,
    pub reach_mean: f64,
    pub reach_se: f64,
    /// Mean reward over every episode of a run (the area under its learning curve per
    /// episode), averaged over runs.
    pub overall_mean: f64,
    pub overall_se: f64,
    pub converged: usize,
    pub seconds_mean: f64,
    /// Bootstrap 95 % intervals of the final reward's and the whole run's mean.
    pub final_ci: Option<(f64, f64)>,
    pub overall_ci: Option<(f64, f64)>,
    /// The common level (cells) and the runs that reached it.
    pub level: f64,
    pub level_reached: usize,
    /// Runs whose final reward is below the level (the reward criterion beside the
    /// detector's).
    pub final_below: usize,
    /// Kaplan-Meier median of the time to the level (`None`: half the runs or more never
    /// reached it).
    pub level_median: Option<f64>,
    /// Runs the detector finds stuck, and of them in an arm or a jam.
    pub stuck: usize,
    pub arm: usize,
    pub jam: usize,
    /// IGAPS: runs whose carried policy (the last stage's start) was already stuck, and
    /// of those the runs still stuck at the end (`None` for other algorithms).
    pub carried_stuck: Option<usize>,
    pub carried_still_stuck: Option<usize>,
    /// Mean reward of the detector's evaluation episodes, and the share of featureless
    /// observations in them (`moore2-144`), averaged over runs.
    pub eval_reward: f64,
    pub featureless: f64,
}

/// The numbers of a finished experiment.
#[derive(Clone, Debug)]
pub struct Analysis {
    pub references: Vec<Reference>,
    /// Per condition, per run.
    pub convergence: Vec<Vec<Convergence>>,
    /// Per condition, per run: the time to the common level (censored at the run's
    /// length when `false`).
    pub level_times: Vec<Vec<Obs>>,
    /// Per condition, per run: the area under the learning curve per episode (the mean
    /// reward over every episode of the run, IGAPS's earlier stages included).
    pub auc: Vec<Vec<f64>>,
    pub summaries: Vec<ConditionSummary>,
}

/// Measures every run against its robot's random-policy reference.
/// The level of `plan` on the robot of `group`: its share of the reward of the baseline
/// it is measured against (`plan.level_of`: the hand-coded policy, or the reference gait).
pub fn level_of(plan: &Plan, references: &[Reference], group: &str) -> f64 {
    let g = plan.baseline_group_of(group).unwrap_or(group);
    references
        .iter()
        .find(|r| r.group == g && r.label == plan.level_of)
        .map_or(f64::INFINITY, |r| plan.level * r.mean)
}

/// Measures every run against its robot's references.
pub fn analyze(plan: &Plan, results: &[Vec<RunOutcome>]) -> Analysis {
    let nc = plan.conditions.len();
    let (cond_res, base_res) = results.split_at(nc.min(results.len()));
    let references: Vec<Reference> = plan
        .baselines
        .iter()
        .zip(base_res)
        .map(|(c, runs)| {
            let r: Vec<f64> = runs
                .iter()
                .flat_map(|o| o.rewards.iter().copied())
                .collect();
            Reference {
                key: c.key.clone(),
                label: c.label.clone(),
                group: c.group.clone(),
                modules: c.modules,
                episodes: r.len(),
                mean: stats::mean(&r),
                se: stats::std_error(&r),
            }
        })
        .collect();
    let random_of = |g: &str| {
        let g = plan.baseline_group_of(g).unwrap_or(g);
        references
            .iter()
            .find(|r| r.group == g && r.label == RANDOM)
            .map(|r| r.mean)
    };
    let convergence: Vec<Vec<Convergence>> = plan
        .conditions
        .iter()
        .zip(cond_res)
        .map(|(c, runs)| {
            runs.iter()
                .map(|o| {
                    plan.rule
                        .measure_from(&o.rewards, o.target_from, random_of(&c.group))
                })
                .collect()
        })
        .collect();
    let level_times: Vec<Vec<Obs>> = plan
        .conditions
        .iter()
        .zip(cond_res)
        .map(|(c, runs)| {
            let level = level_of(plan, &references, &c.group);
            runs.iter()
                .map(
                    |o| match time_to_level(&o.rewards, o.target_from, level, plan.rule.window) {
                        Some(t) => (t as f64, true),
                        None => (o.rewards.len() as f64, false),
                    },
                )
                .collect()
        })
        .collect();
    let summaries = plan
        .conditions
        .iter()
        .enumerate()
        .zip(cond_res.iter().zip(&convergence))
        .map(|((ci, c), (runs, conv))| {
            let finals: Vec<f64> = conv.iter().map(|k| k.final_level).collect();
            let times: Vec<f64> = conv.iter().map(|k| k.censored() as f64).collect();
            let reach: Vec<f64> = conv.iter().map(|k| k.reach_censored() as f64).collect();
            let overall: Vec<f64> = runs.iter().map(|o| stats::mean(&o.rewards)).collect();
            let verdicts: Vec<&crate::optimum::Verdict> =
                runs.iter().filter_map(|o| o.verdict.as_ref()).collect();
            let count = |f: &dyn Fn(&crate::optimum::Verdict) -> bool| {
                verdicts.iter().filter(|v| f(v)).count()
            };
            let lt = &level_times[ci];
            let seed = plan.seed ^ (ci as u64) << 20;
            ConditionSummary {
                key: c.key.clone(),
                label: c.label.clone(),
                group: c.group.clone(),
                modules: c.modules,
                runs: runs.len(),
                final_mean: stats::mean(&finals),
                final_se: stats::std_error(&finals),
                conv_mean: stats::mean(&times),
                conv_se: stats::std_error(&times),
                conv_median: stats::median(&times),
                reach_mean: stats::mean(&reach),
                reach_se: stats::std_error(&reach),
                overall_mean: stats::mean(&overall),
                overall_se: stats::std_error(&overall),
                converged: conv.iter().filter(|k| k.episodes.is_some()).count(),
                seconds_mean: stats::mean(&runs.iter().map(|r| r.seconds).collect::<Vec<_>>()),
                final_ci: bootstrap_mean_ci(&finals, seed),
                overall_ci: bootstrap_mean_ci(&overall, seed + 1),
                level: level_of(plan, &references, &c.group),
                level_reached: lt.iter().filter(|o| o.1).count(),
                final_below: finals
                    .iter()
                    .filter(|&&f| f < level_of(plan, &references, &c.group))
                    .count(),
                level_median: kaplan_meier(lt).median(),
                stuck: count(&|v| v.class.stuck()),
                carried_stuck: runs.iter().any(|o| o.carried.is_some()).then(|| {
                    runs.iter()
                        .filter(|o| o.carried.as_ref().is_some_and(|v| v.class.stuck()))
                        .count()
                }),
                carried_still_stuck: runs.iter().any(|o| o.carried.is_some()).then(|| {
                    runs.iter()
                        .filter(|o| {
                            o.carried.as_ref().is_some_and(|v| v.class.stuck())
                                && o.verdict.as_ref().is_some_and(|v| v.class.stuck())
                        })
                        .count()
                }),
                arm: count(&|v| v.class == crate::optimum::Class::Arm),
                jam: count(&|v| v.class == crate::optimum::Class::Jam),
                eval_reward: stats::mean(&verdicts.iter().map(|v| v.reward).collect::<Vec<_>>()),
                featureless: stats::mean(
                    &verdicts
                        .iter()
                        .map(|v| v.featureless)
                        .filter(|f| f.is_finite())
                        .collect::<Vec<_>>(),
                ),
            }
        })
        .collect();
    let auc = cond_res
        .iter()
        .map(|runs| runs.iter().map(|o| stats::mean(&o.rewards)).collect())
        .collect();
    Analysis {
        references,
        convergence,
        level_times,
        auc,
        summaries,
    }
}
