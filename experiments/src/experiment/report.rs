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
use anyhow::Result;
use learning::output::RunDir;
use plotters::prelude::SeriesLabelPosition;
use std::fmt::Write as _;

/// A CSV writer into memory with `header` written.
fn csv_writer(header: &[&str]) -> Result<csv::Writer<Vec<u8>>> {
    let mut w = csv::Writer::from_writer(Vec::new());
    w.write_record(header)?;
    Ok(w)
}

/// Writes a finished CSV into `dir` atomically.
fn write_csv(dir: &RunDir, name: &str, w: csv::Writer<Vec<u8>>) -> Result<()> {
    let bytes = w
        .into_inner()
        .map_err(|e| anyhow::anyhow!("{name}: {}", e.error()))?;
    dir.write(name, &bytes)
}

fn f4(v: f64) -> String {
    format!("{v:.4}")
}

fn opt(v: Option<f64>, digits: usize) -> String {
    v.map_or(String::new(), |v| format!("{v:.digits$}"))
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
    let mut w = csv_writer(&[
        "condition",
        "label",
        "group",
        "modules",
        "run",
        "seed",
        "episodes",
        "target_from",
        "first_mean",
        "last_mean",
        "final_level",
        "auc",
        "reference_level",
        "band",
        "convergence_episodes",
        "reach_episodes",
        "converged",
        "level",
        "level_episodes",
        "level_reached",
        "class",
        "stuck",
        "eval_walk",
        "eval_arm",
        "eval_jam",
        "eval_reward",
        "featureless_share",
        "carried_class",
        "carried_reward",
        "seconds",
    ])?;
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
            w.write_record([
                c.key.clone(),
                c.label.clone(),
                c.group.clone(),
                c.modules.to_string(),
                r.to_string(),
                o.seed.to_string(),
                o.rewards.len().to_string(),
                o.target_from.to_string(),
                f4(stats::mean(&o.rewards[..w_])),
                f4(stats::mean(&o.rewards[o.rewards.len() - w_..])),
                f4(k.final_level),
                f4(an.auc[ci][r]),
                f4(k.initial_level),
                f4(k.band),
                k.censored().to_string(),
                k.reach_censored().to_string(),
                k.episodes.is_some().to_string(),
                f4(an.summaries[ci].level),
                format!("{lt:.0}"),
                reached.to_string(),
                v.map_or(String::new(), |v| v.class.name().to_string()),
                v.map_or(String::new(), |v| v.class.stuck().to_string()),
                v.map_or(String::new(), |v| v.walk.to_string()),
                v.map_or(String::new(), |v| v.arm.to_string()),
                v.map_or(String::new(), |v| v.jam.to_string()),
                v.map_or(String::new(), |v| f4(v.reward)),
                v.map_or(String::new(), |v| f4(v.featureless)),
                o.carried
                    .as_ref()
                    .map_or(String::new(), |v| v.class.name().to_string()),
                o.carried.as_ref().map_or(String::new(), |v| f4(v.reward)),
                format!("{:.3}", o.seconds),
            ])?;
        }
    }
    write_csv(&dir, "runs.csv", w)?;
    // summary.csv
    let mut w = csv_writer(&[
        "condition",
        "label",
        "group",
        "modules",
        "runs",
        "final_mean",
        "final_se",
        "final_ci_lo",
        "final_ci_hi",
        "auc_mean",
        "auc_se",
        "auc_ci_lo",
        "auc_ci_hi",
        "level",
        "level_reached",
        "level_km_median",
        "final_below_level",
        "stuck",
        "arm",
        "jam",
        "carried_stuck",
        "carried_still_stuck",
        "eval_reward",
        "featureless_share",
        "convergence_mean",
        "convergence_se",
        "convergence_median",
        "reach_mean",
        "reach_se",
        "converged_runs",
        "seconds_per_run",
    ])?;
    for m in &an.summaries {
        w.write_record([
            m.key.clone(),
            m.label.clone(),
            m.group.clone(),
            m.modules.to_string(),
            m.runs.to_string(),
            f4(m.final_mean),
            f4(m.final_se),
            opt(m.final_ci.map(|c| c.0), 4),
            opt(m.final_ci.map(|c| c.1), 4),
            f4(m.overall_mean),
            f4(m.overall_se),
            opt(m.overall_ci.map(|c| c.0), 4),
            opt(m.overall_ci.map(|c| c.1), 4),
            f4(m.level),
            m.level_reached.to_string(),
            opt(m.level_median, 0),
            m.final_below.to_string(),
            m.stuck.to_string(),
            m.arm.to_string(),
            m.jam.to_string(),
            m.carried_stuck.map_or(String::new(), |v| v.to_string()),
            m.carried_still_stuck
                .map_or(String::new(), |v| v.to_string()),
            f4(m.eval_reward),
            f4(m.featureless),
            format!("{:.1}", m.conv_mean),
            format!("{:.1}", m.conv_se),
            format!("{:.1}", m.conv_median),
            format!("{:.1}", m.reach_mean),
            format!("{:.1}", m.reach_se),
            m.converged.to_string(),
            format!("{:.3}", m.seconds_mean),
        ])?;
    }
    write_csv(&dir, "summary.csv", w)?;
    // baselines.csv
    let mut w = csv_writer(&[
        "condition",
        "label",
        "group",
        "modules",
        "episodes",
        "mean_reward",
        "se",
    ])?;
    for r in &an.references {
        w.write_record([
            r.key.clone(),
            r.label.clone(),
            r.group.clone(),
            r.modules.to_string(),
            r.episodes.to_string(),
            f4(r.mean),
            f4(r.se),
        ])?;
    }
    write_csv(&dir, "baselines.csv", w)?;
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
    let mut w = csv_writer(&[
        "group",
        "metric",
        "test",
        "a",
        "b",
        "n_a",
        "n_b",
        "value_a",
        "value_b",
        "statistic",
        "p",
        "holm_p",
        "family_size",
    ])?;
    for (t, hp) in tests.iter().zip(&holm_p) {
        let fam = tests
            .iter()
            .filter(|u| u.metric == t.metric && u.test == t.test)
            .count();
        w.write_record([
            t.group.clone(),
            t.metric.to_string(),
            t.test.to_string(),
            plan.conditions[t.a].key.clone(),
            plan.conditions[t.b].key.clone(),
            an.summaries[t.a].runs.to_string(),
            an.summaries[t.b].runs.to_string(),
            f4(t.value_a),
            f4(t.value_b),
            if t.statistic.is_finite() {
                f4(t.statistic)
            } else {
                String::new()
            },
            format!("{:.3e}", t.p),
            format!("{hp:.3e}"),
            fam.to_string(),
        ])?;
    }
    write_csv(&dir, "tests.csv", w)?;
    let groups: Vec<String> = dedup(plan.conditions.iter().map(|c| c.group.clone()));
    // curves.csv and reward plots, one per group.
    let mut curves = csv_writer(&["condition", "episode", "mean_smoothed_reward", "se"])?;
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
                curves.write_record([
                    c.key.clone(),
                    x.to_string(),
                    format!("{m:.4}"),
                    format!("{e:.4}"),
                ])?;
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
            "{g}: share of runs not yet at the level ({:.0} % of hand-coded), Kaplan-Meier",
            plan.level * 100.0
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
