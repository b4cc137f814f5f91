//! The checks of docs/RESULTS.md that read only the committed CSVs (issue 24, "Fix in
//! docs/RESULTS.md"): nothing is run again, every number comes from `runs.csv` and
//! `tests.csv` under the results directory.
//!
//! ```text
//! cargo run --release -p coordinator --example results_checks -- docs/results
//! ```
//!
//! writes into `docs/results/checks/`:
//! - `km-medians.csv`: every condition's Kaplan-Meier median time to the level with its
//!   95 % confidence interval (Brookmeyer-Crowley: the times where the pointwise
//!   log-log ("exponential Greenwood") 95 % band of S(t) crosses 0.5);
//! - `duplicates.csv`: conditions of one experiment and group whose runs are identical
//!   (every column of `runs.csv` but the names and the wall-clock time);
//! - `holm-dedup.csv`: the Holm families of `igaps-6` and `igaps-10` again, without the
//!   duplicate conditions;
//! - `igaps-recount.csv`: IGAPS's time to the level counted from its last stage's start,
//!   against GAPS's (fig2b at 4-20 modules, large at 70), with the log-rank test;
//! - `size-sweep-family.csv`: one Holm family for the claims table: every log-rank test
//!   of the time to the level between distinct runs of the size sweep (fig2b's 21 and
//!   large's 3 at 70 modules; large's 20-module runs are fig2b's);
//! - `agreement-tost.csv`: two one-sided tests (TOST) of agreement (experience, K = 64)
//!   against pooled learning at 6 modules;
//! - `remedies-shares.csv` (when `remedies/` is there): every condition of the remedies
//!   experiment as a share of the reference gait on its robot (the fastest candidate of
//!   `reference-gait/summary.csv` at that size; `reference_in_run` is the reference gait
//!   the experiment itself ran, at its commit), with a 95 % interval, its
//!   Welch test against GAPS (the robot's reward) and the smallest difference of final
//!   reward that test detects with 80 % power; IGAPS's Kaplan-Meier median time to the
//!   level counted from the run's start and from its last stage's start.
//!
//! and prints the same tables.

use anyhow::{bail, Context, Result};
use experiments::experiment::resample::holm;
use experiments::experiment::stats::{mean, variance};
use experiments::experiment::survival::{kaplan_meier, log_rank, Obs};
use statrs::distribution::{ContinuousCDF, Normal, StudentsT};
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// A table being written as CSV (a field is quoted where it must be: a group name holds
/// commas).
struct Table(csv::Writer<Vec<u8>>);

impl Table {
    fn new(header: &str) -> Table {
        let mut t = Table(csv::Writer::from_writer(Vec::new()));
        // The header's names are plain words: written as they are.
        let _ = t.0.write_record(header.split(','));
        t
    }

    fn row<S: AsRef<str>>(&mut self, fields: impl IntoIterator<Item = S>) -> Result<()> {
        let fields: Vec<String> = fields.into_iter().map(|f| f.as_ref().to_owned()).collect();
        Ok(self.0.write_record(&fields)?)
    }
}

/// One row of a CSV, by column name.
#[derive(Clone, Debug)]
struct Row(BTreeMap<String, String>);

impl Row {
    fn get(&self, k: &str) -> Result<&str> {
        self.0
            .get(k)
            .map(String::as_str)
            .with_context(|| format!("no column {k:?}"))
    }
    fn f64(&self, k: &str) -> Result<f64> {
        let v = self.get(k)?;
        v.parse()
            .with_context(|| format!("column {k:?}: {v:?} is not a number"))
    }
}

fn read_csv(path: &Path) -> Result<Vec<Row>> {
    let mut r = csv::Reader::from_path(path).with_context(|| format!("open {}", path.display()))?;
    let head: Vec<String> = r
        .headers()
        .with_context(|| format!("{}: header", path.display()))?
        .iter()
        .map(str::to_string)
        .collect();
    let mut out = Vec::new();
    for (i, rec) in r.records().enumerate() {
        let rec = rec.with_context(|| format!("{}: line {}", path.display(), i + 2))?;
        out.push(Row(head
            .iter()
            .cloned()
            .zip(rec.iter().map(str::to_string))
            .collect()));
    }
    Ok(out)
}

/// A run's time to the level, censored at the run's length when not reached; with
/// `from_target`, counted from the run's last stage's start (`target_from`).
fn level_obs(r: &Row, from_target: bool) -> Result<Obs> {
    let reached = r.get("level_reached")? == "true";
    let shift = if from_target {
        r.f64("target_from")?
    } else {
        0.0
    };
    let t = if reached {
        r.f64("level_episodes")?
    } else {
        r.f64("episodes")?
    };
    Ok((t - shift, reached))
}

/// The Kaplan-Meier median and its Brookmeyer-Crowley 95 % interval from the log-log
/// transformed pointwise band: (median, lower, upper), `None` where not reached.
pub fn median_ci(obs: &[Obs]) -> (Option<f64>, Option<f64>, Option<f64>) {
    let km = kaplan_meier(obs);
    let z = Normal::new(0.0, 1.0).map_or(1.959_964, |n| n.inverse_cdf(0.975));
    let (lo, hi) = km.median_interval(z);
    (km.median(), lo, hi)
}

fn fmt_opt(v: Option<f64>) -> String {
    v.map_or_else(|| "not reached".to_string(), |x| format!("{x:.0}"))
}

/// Every experiment directory under `root` with a `runs.csv`, in name order.
fn experiments(root: &Path) -> Result<Vec<PathBuf>> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(root)
        .with_context(|| format!("read {}", root.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.join("runs.csv").is_file())
        .collect();
    v.sort();
    Ok(v)
}

/// Rows of one condition, in run order, and the conditions in file order.
fn by_condition(rows: &[Row]) -> Result<Vec<(String, String, Vec<Row>)>> {
    let mut out: Vec<(String, String, Vec<Row>)> = Vec::new();
    for r in rows {
        let c = r.get("condition")?.to_string();
        match out.iter_mut().find(|(k, _, _)| *k == c) {
            Some((_, _, v)) => v.push(r.clone()),
            None => out.push((c, r.get("group")?.to_string(), vec![r.clone()])),
        }
    }
    Ok(out)
}

/// What identifies a run's outcome: every column but the names and the time taken.
fn fingerprint(runs: &[Row]) -> Vec<Vec<(String, String)>> {
    runs.iter()
        .map(|r| {
            r.0.iter()
                .filter(|(k, _)| !matches!(k.as_str(), "condition" | "label" | "seconds"))
                .map(|(k, v)| (k.clone(), v.clone()))
                .collect()
        })
        .collect()
}

struct Out {
    dir: PathBuf,
    report: String,
}

impl Out {
    fn write(&mut self, name: &str, table: Table) -> Result<()> {
        let bytes = table.0.into_inner().context("a table's CSV")?;
        let text = String::from_utf8(bytes).context("a table's CSV")?;
        let path = self.dir.join(name);
        let tmp = self.dir.join(format!(".{name}.tmp"));
        std::fs::write(&tmp, &text).with_context(|| format!("write {}", tmp.display()))?;
        std::fs::rename(&tmp, &path).with_context(|| format!("rename to {}", path.display()))?;
        let _ = writeln!(self.report, "== {name}\n{text}");
        Ok(())
    }
}

fn km_medians(root: &Path, out: &mut Out) -> Result<()> {
    let mut t = Table::new("experiment,condition,group,runs,reached,km_median,ci_lo,ci_hi");
    for dir in experiments(root)? {
        let name = dir
            .file_name()
            .map_or(String::new(), |n| n.to_string_lossy().into_owned());
        let rows = read_csv(&dir.join("runs.csv"))?;
        for (c, g, runs) in by_condition(&rows)? {
            let obs: Vec<Obs> = runs
                .iter()
                .map(|r| level_obs(r, false))
                .collect::<Result<_>>()?;
            let (m, lo, hi) = median_ci(&obs);
            let reached = obs.iter().filter(|o| o.1).count();
            t.row([
                name.clone(),
                c,
                g,
                obs.len().to_string(),
                reached.to_string(),
                fmt_opt(m),
                fmt_opt(lo),
                fmt_opt(hi),
            ])?;
        }
    }
    out.write("km-medians.csv", t)
}

/// Duplicate conditions of each experiment: (experiment, condition, the earlier
/// condition it repeats).
fn duplicates(root: &Path, out: &mut Out) -> Result<Vec<(String, String, String)>> {
    let mut found = Vec::new();
    let mut t = Table::new("experiment,group,condition,same_runs_as");
    for dir in experiments(root)? {
        let name = dir
            .file_name()
            .map_or(String::new(), |n| n.to_string_lossy().into_owned());
        let conds = by_condition(&read_csv(&dir.join("runs.csv"))?)?;
        for (i, (c, g, runs)) in conds.iter().enumerate() {
            let f = fingerprint(runs);
            if let Some((first, _, _)) = conds[..i]
                .iter()
                .find(|(_, g2, r2)| g2 == g && fingerprint(r2) == f)
            {
                t.row([&name, g, c, first])?;
                found.push((name.clone(), c.clone(), first.clone()));
            }
        }
    }
    out.write("duplicates.csv", t)?;
    Ok(found)
}

/// A test of a new family as a table's row: `first`, the test's committed fields, then its
/// Holm-adjusted p `h` in a family of `n`.
fn refamily_row(first: &str, r: &Row, h: f64, n: usize) -> Result<Vec<String>> {
    let mut fields = vec![first.to_string()];
    for k in [
        "group",
        "metric",
        "test",
        "a",
        "b",
        "p",
        "holm_p",
        "family_size",
    ] {
        fields.push(r.get(k)?.to_string());
    }
    fields.extend([format!("{h:.3e}"), n.to_string()]);
    Ok(fields)
}

/// Holm again over each (metric, test) family of a tests.csv, keeping only the tests
/// that `keep` accepts.
fn refamily(rows: &[Row], keep: impl Fn(&Row) -> bool) -> Result<Vec<(Row, f64, usize)>> {
    let mut fams: BTreeMap<(String, String, String), Vec<usize>> = BTreeMap::new();
    for (i, r) in rows.iter().enumerate() {
        if keep(r) {
            fams.entry((
                r.get("experiment").unwrap_or("").to_string(),
                r.get("metric")?.to_string(),
                r.get("test")?.to_string(),
            ))
            .or_default()
            .push(i);
        }
    }
    let mut out = Vec::new();
    for idx in fams.values() {
        let p: Vec<f64> = idx
            .iter()
            .map(|&i| rows[i].f64("p"))
            .collect::<Result<_>>()?;
        for (&i, h) in idx.iter().zip(holm(&p)) {
            out.push((rows[i].clone(), h, idx.len()));
        }
    }
    Ok(out)
}

fn tests_of(root: &Path, exp: &str) -> Result<Vec<Row>> {
    let mut rows = read_csv(&root.join(exp).join("tests.csv"))?;
    for r in &mut rows {
        r.0.insert("experiment".into(), exp.into());
    }
    Ok(rows)
}

fn holm_dedup(root: &Path, dups: &[(String, String, String)], out: &mut Out) -> Result<()> {
    let mut t = Table::new(
        "experiment,group,metric,test,a,b,p,holm_p_committed,family_committed,holm_p_dedup,family_dedup",
    );
    for exp in ["igaps-6", "igaps-10"] {
        let rows = tests_of(root, exp)?;
        let dup = |c: &str| dups.iter().any(|(e, d, _)| e == exp && d == c);
        let again = refamily(&rows, |r| {
            !(dup(r.get("a").unwrap_or("")) || dup(r.get("b").unwrap_or("")))
        })?;
        for (r, h, n) in again {
            t.row(refamily_row(exp, &r, h, n)?)?;
        }
    }
    out.write("holm-dedup.csv", t)
}

fn recount(root: &Path, out: &mut Out) -> Result<()> {
    let mut t = Table::new(
        "experiment,modules,gaps_median,igaps_median_all_episodes,igaps_median_from_last_stage,igaps_from_last_stage_ci_lo,igaps_from_last_stage_ci_hi,mean_last_stage_start,log_rank_p_all,log_rank_p_from_last_stage,recount_earlier",
    );
    let mut sets: Vec<(&str, u32)> = [4, 6, 8, 10, 12, 15, 20]
        .iter()
        .map(|&n| ("fig2b", n))
        .collect();
    sets.push(("large", 70));
    for (exp, n) in sets {
        let rows = read_csv(&root.join(exp).join("runs.csv"))?;
        let pick = |c: String| -> Vec<&Row> {
            rows.iter()
                .filter(|r| r.get("condition").map(|x| x == c).unwrap_or(false))
                .collect()
        };
        let g = pick(format!("gaps-{n}"));
        let i = pick(format!("igaps-{n}"));
        if g.is_empty() || i.is_empty() {
            bail!("{exp}: no gaps-{n} or igaps-{n}");
        }
        let og: Vec<Obs> = g
            .iter()
            .map(|r| level_obs(r, false))
            .collect::<Result<_>>()?;
        let oi: Vec<Obs> = i
            .iter()
            .map(|r| level_obs(r, false))
            .collect::<Result<_>>()?;
        let or: Vec<Obs> = i
            .iter()
            .map(|r| level_obs(r, true))
            .collect::<Result<_>>()?;
        let starts: Vec<f64> = i
            .iter()
            .map(|r| r.f64("target_from"))
            .collect::<Result<_>>()?;
        let (mg, mi, (mr, lo, hi)) = (
            kaplan_meier(&og).median(),
            kaplan_meier(&oi).median(),
            median_ci(&or),
        );
        let p_all = log_rank(&og, &oi).map_or(f64::NAN, |l| l.p);
        let p_re = log_rank(&og, &or).map_or(f64::NAN, |l| l.p);
        let earlier = match (mr, mg) {
            (Some(a), Some(b)) => (a < b).to_string(),
            _ => "undefined".into(),
        };
        t.row([
            exp.to_string(),
            n.to_string(),
            fmt_opt(mg),
            fmt_opt(mi),
            fmt_opt(mr),
            fmt_opt(lo),
            fmt_opt(hi),
            format!("{:.0}", mean(&starts)),
            format!("{p_all:.3e}"),
            format!("{p_re:.3e}"),
            earlier,
        ])?;
    }
    out.write("igaps-recount.csv", t)
}

fn size_sweep(root: &Path, out: &mut Out) -> Result<()> {
    let mut rows = tests_of(root, "fig2b")?;
    rows.extend(
        tests_of(root, "large")?
            .into_iter()
            .filter(|r| r.get("group").map(|g| g == "70 modules").unwrap_or(false)),
    );
    let mut t = Table::new(
        "experiment,group,metric,test,a,b,p,holm_p_own_family,own_family,holm_p_sweep,sweep_family",
    );
    // One family over both experiments: the experiment is not part of its key.
    for r in &mut rows {
        r.0.insert("experiment".into(), String::new());
    }
    let src = |r: &Row| {
        if r.get("group").map(|g| g == "70 modules").unwrap_or(false) {
            "large"
        } else {
            "fig2b"
        }
    };
    for (r, h, n) in refamily(&rows, |r| {
        r.get("metric")
            .map(|m| m == "time_to_level" || m == "final_reward")
            .unwrap_or(false)
            && r.get("test")
                .map(|t| t == "log-rank" || t == "welch")
                .unwrap_or(false)
    })? {
        t.row(refamily_row(src(&r), &r, h, n)?)?;
    }
    out.write("size-sweep-family.csv", t)
}

/// TOST with Welch's standard error: the 90 % interval of mean(b) - mean(a) and the
/// larger of the two one-sided p values for the margin +-`margin`.
fn tost(a: &[f64], b: &[f64], margin: f64) -> (f64, f64, f64, f64) {
    let (va, vb) = (variance(a) / a.len() as f64, variance(b) / b.len() as f64);
    let se = (va + vb).sqrt();
    let df =
        (va + vb).powi(2) / (va * va / (a.len() as f64 - 1.0) + vb * vb / (b.len() as f64 - 1.0));
    let d = mean(b) - mean(a);
    let st = StudentsT::new(0.0, 1.0, df).expect("df > 0");
    let q = st.inverse_cdf(0.95);
    let p_lower = 1.0 - st.cdf((d + margin) / se); // H0: d <= -margin
    let p_upper = st.cdf((d - margin) / se); // H0: d >= margin
    (d, d - q * se, d + q * se, p_lower.max(p_upper))
}

fn agreement_tost(root: &Path, out: &mut Out) -> Result<()> {
    let rows = read_csv(&root.join("agreement-6").join("runs.csv"))?;
    let col = |c: &str, k: &str, f: &dyn Fn(f64) -> f64| -> Result<Vec<f64>> {
        rows.iter()
            .filter(|r| r.get("condition").map(|x| x == c).unwrap_or(false))
            .map(|r| r.f64(k).map(f))
            .collect()
    };
    let mut t = Table::new(
        "comparison,metric,scale,margin,mean_pooled,mean_agreement,difference,ci90_lo,ci90_hi,tost_p,equivalent_at_5pct",
    );
    for c in ["agree-experience-k64-6", "agree-experience-k16-6"] {
        for r in rows.iter().filter(|r| {
            r.get("condition")
                .map(|x| x == c || x == "pooled-6")
                .unwrap_or(false)
        }) {
            if r.get("level_reached")? != "true" {
                bail!("{c}: a censored run; the TOST on times needs every run to reach the level");
            }
        }
        let lp = col("pooled-6", "level_episodes", &f64::ln)?;
        let la = col(c, "level_episodes", &f64::ln)?;
        let comparison = format!("{c} vs pooled-6");
        t.row(tost_row(
            &comparison,
            "time_to_level",
            "log episodes",
            "+-ln 1.25",
            &lp,
            &la,
            1.25f64.ln(),
        ))?;
        let fp = col("pooled-6", "final_level", &|x| x)?;
        let fa = col(c, "final_level", &|x| x)?;
        let margin = 0.1 * mean(&fp);
        let label = format!("+-{margin:.3} (10 % of pooled)");
        t.row(tost_row(
            &comparison,
            "final_reward",
            "cells",
            &label,
            &fp,
            &fa,
            margin,
        ))?;
    }
    out.write("agreement-tost.csv", t)
}

/// A row of agreement-tost.csv: the TOST of `b` against `a` (pooled) for `metric` in
/// `unit`, with the margin +-`margin` (written `margin_label`).
fn tost_row(
    comparison: &str,
    metric: &str,
    unit: &str,
    margin_label: &str,
    a: &[f64],
    b: &[f64],
    margin: f64,
) -> Vec<String> {
    let (d, lo, hi, p) = tost(a, b, margin);
    vec![
        comparison.to_string(),
        metric.into(),
        unit.into(),
        margin_label.into(),
        format!("{:.4}", mean(a)),
        format!("{:.4}", mean(b)),
        format!("{d:.4}"),
        format!("{lo:.4}"),
        format!("{hi:.4}"),
        format!("{p:.3e}"),
        (p < 0.05).to_string(),
    ]
}

/// Welch's t test of two samples: (difference a - b, its standard error, p two-sided).
fn welch(a: &[f64], b: &[f64]) -> (f64, f64, f64) {
    let (na, nb) = (a.len() as f64, b.len() as f64);
    let (va, vb) = (variance(a) / na, variance(b) / nb);
    let se = (va + vb).sqrt();
    let d = mean(a) - mean(b);
    if se == 0.0 {
        return (d, 0.0, if d == 0.0 { 1.0 } else { 0.0 });
    }
    let df = (va + vb).powi(2) / (va * va / (na - 1.0) + vb * vb / (nb - 1.0));
    let p = StudentsT::new(0.0, 1.0, df).map_or(f64::NAN, |t| 2.0 * t.sf((d / se).abs()));
    (d, se, p)
}

/// The remedies experiment against the reference gait (see the module's docs).
fn remedies(root: &Path, out: &mut Out) -> Result<()> {
    let dir = root.join("remedies");
    let runs = read_csv(&dir.join("runs.csv"))?;
    let base = read_csv(&dir.join("baselines.csv"))?;
    let gaits = read_csv(&root.join("reference-gait").join("summary.csv"))?;
    let fastest = |n: u32| -> Result<(String, f64)> {
        let mut best: Option<(String, f64)> = None;
        for r in &gaits {
            if r.get("modules")? == n.to_string() {
                let m = r.f64("mean")?;
                if best.as_ref().is_none_or(|b| m > b.1) {
                    best = Some((r.get("policy")?.to_string(), m));
                }
            }
        }
        best.with_context(|| format!("reference-gait/summary.csv: no policy at {n} modules"))
    };
    let z = |q: f64| Normal::new(0.0, 1.0).map_or(f64::NAN, |n| n.inverse_cdf(q));
    let (z975, z80) = (z(0.975), z(0.8));
    let mut t = Table::new(
        "condition,label,modules,runs,final_mean,final_se,reference_policy,reference,reference_in_run,share,share_lo,share_hi,diff_vs_gaps,p_vs_gaps,mdd80_vs_gaps,km_median_from_start,km_median_from_last_stage,mean_last_stage_start",
    );
    let finals =
        |rows: &[Row]| -> Result<Vec<f64>> { rows.iter().map(|r| r.f64("final_level")).collect() };
    let conds = by_condition(&runs)?;
    for (c, g, rows) in &conds {
        let n: u32 = rows[0].get("modules")?.parse().context("modules")?;
        let (reference_policy, reference) = fastest(n)?;
        let in_run = base
            .iter()
            .find(|b| {
                b.get("group").ok() == Some(g.as_str())
                    && b.get("label").ok() == Some("reference gait")
            })
            .with_context(|| format!("remedies/baselines.csv: no reference gait for {g}"))?
            .f64("mean_reward")?;
        let f = finals(rows)?;
        let (m, se) = (mean(&f), (variance(&f) / f.len() as f64).sqrt());
        let gaps = conds
            .iter()
            .find(|(k, gg, _)| gg == g && *k == format!("gaps-{n}"))
            .with_context(|| format!("remedies: no gaps-{n}"))?;
        let fg = finals(&gaps.2)?;
        let (d, dse, p) = welch(&f, &fg);
        let staged = rows
            .iter()
            .any(|r| r.f64("target_from").is_ok_and(|x| x > 0.0));
        let km = |from_last: bool| -> Result<String> {
            let obs: Vec<Obs> = rows
                .iter()
                .map(|r| level_obs(r, from_last))
                .collect::<Result<_>>()?;
            Ok(fmt_opt(kaplan_meier(&obs).median()))
        };
        let starts: Vec<f64> = rows
            .iter()
            .map(|r| r.f64("target_from"))
            .collect::<Result<_>>()?;
        let label = rows[0].get("label")?;
        let f4 = |x: f64| format!("{x:.4}");
        t.row([
            c.clone(),
            label.to_string(),
            n.to_string(),
            f.len().to_string(),
            f4(m),
            f4(se),
            reference_policy,
            f4(reference),
            f4(in_run),
            f4(m / reference),
            f4((m - z975 * se) / reference),
            f4((m + z975 * se) / reference),
            f4(d),
            format!("{p:.3e}"),
            f4((z975 + z80) * dse),
            km(false)?,
            if staged { km(true)? } else { String::new() },
            format!("{:.0}", mean(&starts)),
        ])?;
    }
    out.write("remedies-shares.csv", t)
}

fn main() -> Result<()> {
    let root = PathBuf::from(
        std::env::args()
            .nth(1)
            .unwrap_or_else(|| "docs/results".into()),
    );
    let dir = root.join("checks");
    std::fs::create_dir_all(&dir).with_context(|| format!("create {}", dir.display()))?;
    let mut out = Out {
        dir,
        report: String::new(),
    };
    km_medians(&root, &mut out)?;
    let dups = duplicates(&root, &mut out)?;
    holm_dedup(&root, &dups, &mut out)?;
    recount(&root, &mut out)?;
    size_sweep(&root, &mut out)?;
    agreement_tost(&root, &mut out)?;
    if root.join("remedies").join("runs.csv").is_file() {
        remedies(&root, &mut out)?;
    }
    print!("{}", out.report);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Ten events at 1..10, no censoring: S = 0.9, 0.8, ..., the median 5. The lower end
    /// of the log-log band at t = 1 (S = 0.9, Greenwood sum 1/90) is
    /// 0.9^exp(1.96 * 0.10541 / 0.10536) = 0.9^7.10 = 0.473 <= 0.5: the interval's lower
    /// limit is 1. Its upper limit is worked out in the test.
    #[test]
    fn median_interval_of_ten_uncensored_events() {
        let obs: Vec<Obs> = (1..=10).map(|t| (f64::from(t), true)).collect();
        let (m, lo, hi) = median_ci(&obs);
        assert_eq!(m, Some(5.0));
        assert_eq!(lo, Some(1.0));
        // By hand: Greenwood sums 1/90+1/72+1/56+1/42+1/30+1/20 = 0.15 at t = 6 (S = 0.4),
        // se = sqrt(0.15) / ln(2.5) = 0.4227, upper = 0.4^exp(-0.8285) = 0.4^0.4367 = 0.670;
        // t = 7 (S = 0.3): sum 0.15 + 1/12 = 0.2333, se = 0.4831 / 1.204 = 0.4012,
        // upper = 0.3^exp(-0.7864) = 0.3^0.4555 = 0.578; t = 8 (S = 0.2): sum 0.2333 + 1/6
        // = 0.4, se = 0.6325 / 1.6094 = 0.3930, upper = 0.2^exp(-0.7702) = 0.2^0.4629
        // = 0.475 <= 0.5: the upper limit is 8.
        assert_eq!(hi, Some(8.0));
    }

    #[test]
    fn median_interval_with_most_runs_censored_is_open() {
        let obs: Vec<Obs> = vec![
            (1.0, true),
            (2.0, true),
            (3.0, false),
            (3.0, false),
            (3.0, false),
        ];
        let (m, _, hi) = median_ci(&obs);
        assert_eq!(m, None);
        assert_eq!(hi, None);
    }

    #[test]
    fn tost_finds_equal_samples_equivalent_and_shifted_ones_not() {
        let a = [1.0, 2.0, 3.0, 4.0, 5.0, 1.5, 2.5, 3.5, 4.5, 3.0];
        let (d, lo, hi, p) = tost(&a, &a, 2.0);
        assert_eq!(d, 0.0);
        assert!(lo < 0.0 && hi > 0.0 && p < 0.05);
        let b: Vec<f64> = a.iter().map(|x| x + 3.0).collect();
        let (_, _, _, p) = tost(&a, &b, 2.0);
        assert!(p > 0.5);
    }
}
