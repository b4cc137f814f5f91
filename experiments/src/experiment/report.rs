//! Writing a finished experiment: `runs.csv`, `summary.csv`, `baselines.csv`,
//! `tests.csv`, `curves.csv` (all with `csv::Writer`), the PNG plots, and the text report.

use super::analysis::{analyze, band, Analysis, ConditionSummary};
use super::args::ExperimentName;
use super::plan::{Plan, HANDCODED};
use super::pool::RunOutcome;
use super::resample::{fisher_exact, holm};
use super::stats;
use super::survival::{kaplan_meier, log_rank};
use crate::plot::{errorbar_plot, errorbar_plot_named, reward_plot, Band, ErrorSeries, HLine};
use anyhow::{Context, Result};
use learning::output::RunDir;
use learning::table::{self, Exp, Fixed, Shortest};
use plotters::prelude::SeriesLabelPosition;
use serde::Serialize;
use std::fmt::Write as _;

/// Writes the CSV of `rows` (its header the fields of `R`) into `dir` atomically.
fn write_csv<R: Serialize + Default>(
    dir: &RunDir,
    name: &str,
    rows: impl IntoIterator<Item = R>,
) -> Result<()> {
    let bytes = table::to_bytes(rows).with_context(|| format!("writing {name}"))?;
    dir.write(name, &bytes)
}

/// A row of `runs.csv`: one run.
#[derive(Default, Serialize)]
struct RunRow<'a> {
    condition: &'a str,
    label: &'a str,
    group: &'a str,
    modules: u32,
    run: usize,
    seed: u64,
    episodes: usize,
    target_from: usize,
    first_mean: Fixed<4>,
    last_mean: Fixed<4>,
    final_level: Fixed<4>,
    auc: Fixed<4>,
    reference_level: Fixed<4>,
    band: Fixed<4>,
    convergence_episodes: usize,
    reach_episodes: usize,
    converged: bool,
    level: Fixed<4>,
    level_episodes: Fixed<0>,
    level_reached: bool,
    class: Option<&'static str>,
    stuck: Option<bool>,
    eval_walk: Option<u32>,
    eval_arm: Option<u32>,
    eval_jam: Option<u32>,
    eval_reward: Option<Fixed<4>>,
    featureless_share: Option<Fixed<4>>,
    carried_class: Option<&'static str>,
    carried_reward: Option<Fixed<4>>,
    seconds: Fixed<3>,
}

/// A row of `summary.csv`: one condition.
#[derive(Default, Serialize)]
struct SummaryRow<'a> {
    condition: &'a str,
    label: &'a str,
    group: &'a str,
    modules: u32,
    runs: usize,
    final_mean: Fixed<4>,
    final_se: Fixed<4>,
    final_ci_lo: Option<Fixed<4>>,
    final_ci_hi: Option<Fixed<4>>,
    auc_mean: Fixed<4>,
    auc_se: Fixed<4>,
    auc_ci_lo: Option<Fixed<4>>,
    auc_ci_hi: Option<Fixed<4>>,
    level: Fixed<4>,
    level_reached: usize,
    level_km_median: Option<Fixed<0>>,
    final_below_level: usize,
    stuck: usize,
    arm: usize,
    jam: usize,
    carried_stuck: Option<usize>,
    carried_still_stuck: Option<usize>,
    eval_reward: Fixed<4>,
    featureless_share: Fixed<4>,
    convergence_mean: Fixed<1>,
    convergence_se: Fixed<1>,
    convergence_median: Fixed<1>,
    reach_mean: Fixed<1>,
    reach_se: Fixed<1>,
    converged_runs: usize,
    seconds_per_run: Fixed<3>,
}

/// A row of `baselines.csv`: one reference policy's condition.
#[derive(Default, Serialize)]
struct BaselineRow<'a> {
    condition: &'a str,
    label: &'a str,
    group: &'a str,
    modules: u32,
    episodes: usize,
    mean_reward: Fixed<4>,
    se: Fixed<4>,
}

/// A row of `tests.csv`: one test with Holm's correction over its family.
#[derive(Default, Serialize)]
struct TestLine<'a> {
    group: &'a str,
    metric: &'a str,
    test: &'a str,
    a: &'a str,
    b: &'a str,
    n_a: usize,
    n_b: usize,
    value_a: Fixed<4>,
    value_b: Fixed<4>,
    /// Empty where the test has none (Fisher's).
    statistic: Option<Fixed<4>>,
    p: Exp<3>,
    holm_p: Exp<3>,
    family_size: usize,
}

/// A row of `curves.csv`: a point of a condition's mean smoothed curve.
#[derive(Default, Serialize)]
struct CurvePoint<'a> {
    condition: &'a str,
    episode: Shortest,
    mean_smoothed_reward: Fixed<4>,
    se: Fixed<4>,
}

/// The pairs of conditions (indices) that the tests compare: within each group, every
/// condition against the plan's reference label, or every pair.
pub fn test_pairs(plan: &Plan) -> Vec<(usize, usize)> {
    let groups = dedup(plan.conditions.iter().map(|c| c.group.clone()));
    let mut v = Vec::new();
    for g in &groups {
        let idx: Vec<usize> = (0..plan.conditions.len())
            .filter(|&i| &plan.conditions[i].group == g)
            .collect();
        match &plan.reference {
            Some(label) => {
                if let Some(&r) = idx.iter().find(|&&i| &plan.conditions[i].label == label) {
                    v.extend(idx.iter().filter(|&&i| i != r).map(|&i| (r, i)));
                }
            }
            None => {
                for (ai, &a) in idx.iter().enumerate() {
                    v.extend(idx[ai + 1..].iter().map(|&b| (a, b)));
                }
            }
        }
    }
    v
}

/// One row of `tests.csv` before the Holm column.
struct TestRow {
    group: String,
    metric: &'static str,
    test: &'static str,
    a: usize,
    b: usize,
    value_a: f64,
    value_b: f64,
    statistic: f64,
    p: f64,
}

/// Every test of the experiment: final reward and area under the curve (Welch and
/// Mann-Whitney), the time to the common level (log-rank, censored runs kept as censored),
/// and the stuck counts (Fisher's exact test).
fn tests_of(plan: &Plan, an: &Analysis) -> Vec<TestRow> {
    let mut rows = Vec::new();
    for (a, b) in test_pairs(plan) {
        let (sa, sb) = (&an.summaries[a], &an.summaries[b]);
        let group = plan.conditions[a].group.clone();
        let finals =
            |i: usize| -> Vec<f64> { an.convergence[i].iter().map(|k| k.final_level).collect() };
        let mut two = |metric: &'static str, va: Vec<f64>, vb: Vec<f64>| {
            if let Some(w) = stats::welch(&va, &vb) {
                rows.push(TestRow {
                    group: group.clone(),
                    metric,
                    test: "welch",
                    a,
                    b,
                    value_a: stats::mean(&va),
                    value_b: stats::mean(&vb),
                    statistic: w.t,
                    p: w.p,
                });
            }
            if let Some(m) = stats::mann_whitney(&va, &vb) {
                rows.push(TestRow {
                    group: group.clone(),
                    metric,
                    test: if m.exact {
                        "mann-whitney exact"
                    } else {
                        "mann-whitney normal"
                    },
                    a,
                    b,
                    value_a: stats::mean(&va),
                    value_b: stats::mean(&vb),
                    statistic: m.u,
                    p: m.p,
                });
            }
        };
        two("final_reward", finals(a), finals(b));
        two("auc", an.auc[a].clone(), an.auc[b].clone());
        if let Some(lr) = log_rank(&an.level_times[a], &an.level_times[b]) {
            rows.push(TestRow {
                group: group.clone(),
                metric: "time_to_level",
                test: "log-rank",
                a,
                b,
                value_a: sa.level_median.unwrap_or(f64::NAN),
                value_b: sb.level_median.unwrap_or(f64::NAN),
                statistic: lr.chi2,
                p: lr.p,
            });
        }
        rows.push(TestRow {
            group,
            metric: "stuck",
            test: "fisher",
            a,
            b,
            value_a: sa.stuck as f64,
            value_b: sb.stuck as f64,
            statistic: f64::NAN,
            p: fisher_exact(
                sa.stuck as u64,
                sa.runs as u64,
                sb.stuck as u64,
                sb.runs as u64,
            ),
        });
    }
    rows
}

/// Writes the CSVs and plots of a finished experiment; returns the text of its report.
pub fn report(plan: &Plan, results: &[Vec<RunOutcome>], out: &std::path::Path) -> Result<String> {
    let dir = RunDir::create(out)?;
    let nc = plan.conditions.len();
    let cond_res = &results[..nc.min(results.len())];
    let an = analyze(plan, results);
    // runs.csv
    let mut runs_csv = Vec::new();
    for (ci, ((c, runs), conv)) in plan
        .conditions
        .iter()
        .zip(cond_res)
        .zip(&an.convergence)
        .enumerate()
    {
        for (r, (o, k)) in runs.iter().zip(conv).enumerate() {
            let w_ = plan.rule.window.min(o.rewards.len()).max(1);
            let (lt, reached) = an.level_times[ci][r];
            let v = o.verdict.as_ref();
            runs_csv.push(RunRow {
                condition: &c.key,
                label: &c.label,
                group: &c.group,
                modules: c.modules,
                run: r,
                seed: o.seed,
                episodes: o.rewards.len(),
                target_from: o.target_from,
                first_mean: Fixed(stats::mean(&o.rewards[..w_])),
                last_mean: Fixed(stats::mean(&o.rewards[o.rewards.len() - w_..])),
                final_level: Fixed(k.final_level),
                auc: Fixed(an.auc[ci][r]),
                reference_level: Fixed(k.initial_level),
                band: Fixed(k.band),
                convergence_episodes: k.censored(),
                reach_episodes: k.reach_censored(),
                converged: k.episodes.is_some(),
                level: Fixed(an.summaries[ci].level),
                level_episodes: Fixed(lt),
                level_reached: reached,
                class: v.map(|v| v.class.name()),
                stuck: v.map(|v| v.class.stuck()),
                eval_walk: v.map(|v| v.walk),
                eval_arm: v.map(|v| v.arm),
                eval_jam: v.map(|v| v.jam),
                eval_reward: v.map(|v| Fixed(v.reward)),
                featureless_share: v.map(|v| Fixed(v.featureless)),
                carried_class: o.carried.as_ref().map(|v| v.class.name()),
                carried_reward: o.carried.as_ref().map(|v| Fixed(v.reward)),
                seconds: Fixed(o.seconds),
            });
        }
    }
    write_csv(&dir, "runs.csv", runs_csv)?;
    // summary.csv
    let summary = an.summaries.iter().map(|m| SummaryRow {
        condition: &m.key,
        label: &m.label,
        group: &m.group,
        modules: m.modules,
        runs: m.runs,
        final_mean: Fixed(m.final_mean),
        final_se: Fixed(m.final_se),
        final_ci_lo: m.final_ci.map(|c| Fixed(c.0)),
        final_ci_hi: m.final_ci.map(|c| Fixed(c.1)),
        auc_mean: Fixed(m.overall_mean),
        auc_se: Fixed(m.overall_se),
        auc_ci_lo: m.overall_ci.map(|c| Fixed(c.0)),
        auc_ci_hi: m.overall_ci.map(|c| Fixed(c.1)),
        level: Fixed(m.level),
        level_reached: m.level_reached,
        level_km_median: m.level_median.map(Fixed),
        final_below_level: m.final_below,
        stuck: m.stuck,
        arm: m.arm,
        jam: m.jam,
        carried_stuck: m.carried_stuck,
        carried_still_stuck: m.carried_still_stuck,
        eval_reward: Fixed(m.eval_reward),
        featureless_share: Fixed(m.featureless),
        convergence_mean: Fixed(m.conv_mean),
        convergence_se: Fixed(m.conv_se),
        convergence_median: Fixed(m.conv_median),
        reach_mean: Fixed(m.reach_mean),
        reach_se: Fixed(m.reach_se),
        converged_runs: m.converged,
        seconds_per_run: Fixed(m.seconds_mean),
    });
    write_csv(&dir, "summary.csv", summary)?;
    // baselines.csv
    let baselines = an.references.iter().map(|r| BaselineRow {
        condition: &r.key,
        label: &r.label,
        group: &r.group,
        modules: r.modules,
        episodes: r.episodes,
        mean_reward: Fixed(r.mean),
        se: Fixed(r.se),
    });
    write_csv(&dir, "baselines.csv", baselines)?;
    // tests.csv, with Holm's correction over each (metric, test) family of the experiment.
    let tests = tests_of(plan, &an);
    let mut holm_p = vec![f64::NAN; tests.len()];
    let families = dedup(tests.iter().map(|t| format!("{}/{}", t.metric, t.test)));
    for f in &families {
        let idx: Vec<usize> = (0..tests.len())
            .filter(|&i| &format!("{}/{}", tests[i].metric, tests[i].test) == f)
            .collect();
        let adj = holm(&idx.iter().map(|&i| tests[i].p).collect::<Vec<_>>());
        for (&i, p) in idx.iter().zip(adj) {
            holm_p[i] = p;
        }
    }
    let test_lines = tests.iter().zip(&holm_p).map(|(t, hp)| TestLine {
        group: &t.group,
        metric: t.metric,
        test: t.test,
        a: &plan.conditions[t.a].key,
        b: &plan.conditions[t.b].key,
        n_a: an.summaries[t.a].runs,
        n_b: an.summaries[t.b].runs,
        value_a: Fixed(t.value_a),
        value_b: Fixed(t.value_b),
        statistic: t.statistic.is_finite().then_some(Fixed(t.statistic)),
        p: Exp(t.p),
        holm_p: Exp(*hp),
        family_size: tests
            .iter()
            .filter(|u| u.metric == t.metric && u.test == t.test)
            .count(),
    });
    write_csv(&dir, "tests.csv", test_lines)?;
    let groups: Vec<String> = dedup(plan.conditions.iter().map(|c| c.group.clone()));
    // curves.csv and reward plots, one per group.
    let mut curves = Vec::new();
    let mut plots = Vec::new();
    for g in &groups {
        let mut bands = Vec::new();
        for (c, runs) in plan
            .conditions
            .iter()
            .zip(cond_res)
            .filter(|(c, _)| &c.group == g)
        {
            let label = if agent::learners::of(c.cfg.algorithm).staged() {
                format!(
                    "{} (stage of {} modules; earlier stages not shown)",
                    c.label, c.modules
                )
            } else {
                c.label.clone()
            };
            let b = band(
                &label,
                runs,
                plan.rule.window,
                (plan.episodes as usize / 400).max(1),
            );
            for ((x, m), e) in b.x.iter().zip(&b.mean).zip(&b.se) {
                curves.push(CurvePoint {
                    condition: &c.key,
                    episode: Shortest(*x),
                    mean_smoothed_reward: Fixed(*m),
                    se: Fixed(*e),
                });
            }
            bands.push(b);
        }
        let bg = plan.baseline_group_of(g).unwrap_or(g);
        let lines: Vec<HLine> = an
            .references
            .iter()
            .filter(|r| r.group == bg)
            .map(|r| HLine {
                label: format!("{} ({:.1})", r.label, r.mean),
                y: r.mean,
            })
            .collect();
        let file = match plan.name {
            ExperimentName::Fig2a => "fig2a.png".to_string(),
            _ => format!("{}-{}.png", plan.name.name(), slug(g)),
        };
        let title = format!(
            "{}: smoothed reward ({}-episode mean), mean of {} runs +- 1 s.e.",
            g, plan.rule.window, plan.runs
        );
        reward_plot(
            &out.join(&file),
            &title,
            "episode",
            "reward (cells East per episode)",
            &bands,
            &lines,
        )?;
        plots.push(file);
    }
    write_csv(&dir, "curves.csv", curves)?;
    // Convergence against modules (fig2b), and final level against modules.
    if matches!(plan.name, ExperimentName::Fig2b | ExperimentName::Large) {
        let labels: Vec<String> = dedup(plan.conditions.iter().map(|c| c.label.clone()));
        let series = |f: &dyn Fn(&ConditionSummary) -> (f64, f64)| -> Vec<ErrorSeries> {
            labels
                .iter()
                .map(|l| ErrorSeries {
                    label: l.clone(),
                    points: an
                        .summaries
                        .iter()
                        .filter(|m| &m.label == l)
                        .map(|m| {
                            let (v, e) = f(m);
                            (f64::from(m.modules), v, e)
                        })
                        .collect(),
                })
                .collect()
        };
        let file = format!("{}-convergence.png", plan.name.name());
        errorbar_plot(
            &out.join(&file),
            &format!("Mean convergence time, {} runs each (+- 1 s.e.; a run that never learns counts {})", plan.runs, plan.episodes),
            "modules",
            "episodes to converge",
            &series(&|m| (m.conv_mean, m.conv_se)),
            SeriesLabelPosition::LowerRight,
        )?;
        plots.push(file);
        // The speed measure: Kaplan-Meier median time to the common level (sizes where
        // half the runs or more never reach it are left out of the line).
        let medians: Vec<ErrorSeries> = labels
            .iter()
            .map(|l| ErrorSeries {
                label: l.clone(),
                points: an
                    .summaries
                    .iter()
                    .filter(|m| &m.label == l)
                    .filter_map(|m| m.level_median.map(|v| (f64::from(m.modules), v, 0.0)))
                    .collect(),
            })
            .collect();
        let file = format!("{}-level.png", plan.name.name());
        if medians.iter().any(|m| !m.points.is_empty()) {
            let title = format!(
                "Median episodes to {:.0} % of the hand-coded reward (Kaplan-Meier, {} runs; \
                 missing: not reached by half of them)",
                plan.level * 100.0,
                plan.runs
            );
            errorbar_plot(
                &out.join(&file),
                &title,
                "modules",
                "episodes (IGAPS: all its stages)",
                &medians,
                SeriesLabelPosition::UpperLeft,
            )?;
            plots.push(file);
        }
        let file = format!("{}-reach.png", plan.name.name());
        errorbar_plot(
            &out.join(&file),
            &format!("Mean rise time (first arrival in the band of the final level), {} runs each (+- 1 s.e.)", plan.runs),
            "modules",
            "episodes to first reach the final level's band",
            &series(&|m| (m.reach_mean, m.reach_se)),
            SeriesLabelPosition::UpperLeft,
        )?;
        plots.push(file);
        let file = format!("{}-final.png", plan.name.name());
        let mut final_series = series(&|m| (m.final_mean, m.final_se));
        final_series.push(ErrorSeries {
            label: HANDCODED.into(),
            points: an
                .references
                .iter()
                .filter(|r| r.label == HANDCODED)
                .map(|r| (f64::from(r.modules), r.mean, r.se))
                .collect(),
        });
        errorbar_plot(
            &out.join(&file),
            &format!(
                "Final reward (mean of the last 10 % of episodes), {} runs each (+- 1 s.e.)",
                plan.runs
            ),
            "modules",
            "reward (cells East per episode)",
            &final_series,
            SeriesLabelPosition::UpperRight,
        )?;
        plots.push(file);
    }
    // Survival curves of the time to the common level, one per group.
    for g in &groups {
        let idx: Vec<usize> = (0..nc)
            .filter(|&i| &plan.conditions[i].group == g)
            .collect();
        let bands: Vec<Band> = idx
            .iter()
            .map(|&i| {
                let km = kaplan_meier(&an.level_times[i]);
                let mut b = Band {
                    label: plan.conditions[i].label.clone(),
                    x: vec![0.0],
                    mean: vec![1.0],
                    se: vec![0.0],
                };
                let mut s = 1.0;
                for (t, v) in km.times.iter().zip(&km.survival) {
                    b.x.extend([*t, *t]);
                    b.mean.extend([s, *v]);
                    b.se.extend([0.0, 0.0]);
                    s = *v;
                }
                b.x.push(f64::from(plan.episodes));
                b.mean.push(s);
                b.se.push(0.0);
                b
            })
            .collect();
        let file = format!("survival-{}.png", slug(g));
        let title = format!(
            "{g}: share of runs not yet at the level ({:.0} % of {}), Kaplan-Meier",
            plan.level * 100.0,
            plan.level_of
        );
        reward_plot(
            &out.join(&file),
            &title,
            "episode",
            "share of runs below the level",
            &bands,
            &[],
        )?;
        plots.push(file);
    }
    // Stuck runs against the temperature schedule (regime), one plot per robot size.
    if plan.name == ExperimentName::Regime {
        let sizes = dedup(plan.conditions.iter().map(|c| c.modules.to_string()));
        let labels = dedup(plan.conditions.iter().map(|c| c.label.clone()));
        for n in &sizes {
            let scheds = dedup(
                plan.conditions
                    .iter()
                    .filter(|c| &c.modules.to_string() == n)
                    .map(|c| c.group.clone()),
            );
            let series: Vec<ErrorSeries> = labels
                .iter()
                .map(|l| ErrorSeries {
                    label: l.clone(),
                    points: an
                        .summaries
                        .iter()
                        .filter(|m| &m.label == l && &m.modules.to_string() == n)
                        .map(|m| {
                            let x = scheds.iter().position(|g| g == &m.group).unwrap_or(0);
                            ((x + 1) as f64, m.stuck as f64, 0.0)
                        })
                        .collect(),
                })
                .collect();
            let names: Vec<String> = scheds
                .iter()
                .map(|g| g.rsplit("beta ").next().unwrap_or(g).to_string())
                .collect();
            let file = format!("regime-stuck-{n}-modules.png");
            errorbar_plot_named(
                &out.join(&file),
                &format!(
                    "{n} modules: runs stuck in a local optimum, of {}",
                    plan.runs
                ),
                "temperature schedule",
                "runs stuck in a local optimum",
                &series,
                SeriesLabelPosition::UpperLeft,
                &names,
            )?;
            plots.push(file);
        }
    }
    // The text report.
    let mut t = String::new();
    let _ = writeln!(
        t,
        "{}: {} runs x {} episodes per condition, seed {}",
        plan.name.name(),
        plan.runs,
        plan.episodes,
        plan.seed
    );
    let _ = writeln!(
        t,
        "{:<44} {:<28} {:>16} {:>16} {:>18} {:>9} {:>7}",
        "condition",
        "group",
        "final reward",
        "mean over run",
        "time to level (KM)",
        "stuck",
        "s/run"
    );
    for m in &an.summaries {
        let _ = writeln!(
            t,
            "{:<44} {:<28} {:>7.2} +- {:<5.2} {:>7.2} +- {:<5.2} {:>8} ({:>2}/{:<2}) {:>3}/{:<2}({}a) {:>7.2}",
            m.label,
            m.group,
            m.final_mean,
            m.final_se,
            m.overall_mean,
            m.overall_se,
            m.level_median.map_or("-".to_string(), |v| format!("{v:.0}")),
            m.level_reached,
            m.runs,
            m.stuck,
            m.runs,
            m.arm,
            m.seconds_mean
        );
    }
    for r in &an.references {
        let _ = writeln!(
            t,
            "{:<32} {:<18} {:>7.2} +- {:<5.2} (mean over {} episodes)",
            r.label, r.group, r.mean, r.se, r.episodes
        );
    }
    let _ = writeln!(t, "plots: {}", plots.join(", "));
    Ok(t)
}

fn slug(s: &str) -> String {
    let mut out = String::new();
    for ch in s.chars() {
        if ch.is_ascii_alphanumeric() {
            out.push(ch.to_ascii_lowercase());
        } else if !out.ends_with('-') {
            out.push('-');
        }
    }
    out.trim_matches('-').to_string()
}

fn dedup(it: impl Iterator<Item = String>) -> Vec<String> {
    let mut v: Vec<String> = Vec::new();
    for s in it {
        if !v.contains(&s) {
            v.push(s);
        }
    }
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    fn header<R: Serialize + Default>() -> String {
        table::header::<R>()
            .expect("header")
            .iter()
            .collect::<Vec<_>>()
            .join(",")
    }

    /// The files' columns as the reports have always had them.
    #[test]
    fn the_tables_have_their_columns() {
        assert_eq!(
            header::<RunRow>(),
            "condition,label,group,modules,run,seed,episodes,target_from,first_mean,last_mean,\
             final_level,auc,reference_level,band,convergence_episodes,reach_episodes,converged,\
             level,level_episodes,level_reached,class,stuck,eval_walk,eval_arm,eval_jam,\
             eval_reward,featureless_share,carried_class,carried_reward,seconds"
        );
        assert_eq!(
            header::<SummaryRow>(),
            "condition,label,group,modules,runs,final_mean,final_se,final_ci_lo,final_ci_hi,\
             auc_mean,auc_se,auc_ci_lo,auc_ci_hi,level,level_reached,level_km_median,\
             final_below_level,stuck,arm,jam,carried_stuck,carried_still_stuck,eval_reward,\
             featureless_share,convergence_mean,convergence_se,convergence_median,reach_mean,\
             reach_se,converged_runs,seconds_per_run"
        );
        assert_eq!(header::<SummaryRow>().split(',').count(), 31);
        assert_eq!(
            header::<BaselineRow>(),
            "condition,label,group,modules,episodes,mean_reward,se"
        );
        assert_eq!(
            header::<TestLine>(),
            "group,metric,test,a,b,n_a,n_b,value_a,value_b,statistic,p,holm_p,family_size"
        );
        assert_eq!(
            header::<CurvePoint>(),
            "condition,episode,mean_smoothed_reward,se"
        );
    }

    #[test]
    fn empty_fields_and_formats_are_as_before() {
        let t = TestLine {
            group: "g, with a comma",
            metric: "stuck",
            test: "fisher",
            a: "x",
            b: "y",
            n_a: 3,
            n_b: 4,
            value_a: Fixed(1.0),
            value_b: Fixed(2.5),
            statistic: None,
            p: Exp(0.012345),
            holm_p: Exp(f64::NAN),
            family_size: 2,
        };
        let text = String::from_utf8(table::to_bytes([t]).expect("csv")).expect("utf-8");
        let want = format!(
            "\"g, with a comma\",stuck,fisher,x,y,3,4,1.0000,2.5000,,{:.3e},NaN,2",
            0.012345
        );
        assert_eq!(text.lines().nth(1), Some(want.as_str()));
    }
}
