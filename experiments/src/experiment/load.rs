//! Reading a finished experiment's runs back from its directory (`--replot`).

use super::plan::Plan;
use super::pool::{all_conditions, verdict_of, RunOutcome};
use anyhow::{bail, Context, Result};
use shared::config::RunConfig;
use shared::policy_file::PolicyFile;

/// Reads back the runs of `plan` that `execute_plan` wrote under `out` (the detector is
/// run again on each saved policy: the same verdict, since it is seeded by the run).
pub fn load_plan(plan: &Plan, out: &std::path::Path) -> Result<Vec<Vec<RunOutcome>>> {
    let mut results = Vec::new();
    for (c, runs) in all_conditions(plan) {
        let mut v = Vec::with_capacity(runs);
        for r in 0..runs {
            let dir = out.join(&c.key).join(format!("run-{r:02}"));
            let rows = learning::output::read_curve(&dir.join("curve.csv"))?;
            let cfg = RunConfig::load(&dir.join("run.toml"))
                .with_context(|| format!("{}: run.toml", dir.display()))?;
            if rows.len() != cfg.episodes as usize || (!c.baseline && cfg.episodes != plan.episodes)
            {
                bail!(
                    "{}: {} episodes saved, the settings ask for {} (rerun without --replot, or give the same --episodes)",
                    dir.display(),
                    rows.len(),
                    if c.baseline { cfg.episodes } else { plan.episodes }
                );
            }
            let seconds =
                learning::output::read_total_seconds(&dir.join("timings.csv")).unwrap_or(0.0);
            let stages = dir.join("stages.csv");
            let target_from = if stages.exists() {
                learning::igaps::read_stages(&stages)?
                    .last()
                    .map(|s| s.first_episode as usize)
                    .with_context(|| format!("{}: no stages", stages.display()))?
            } else {
                0
            };
            let verdict_in = |file: &str| -> Result<_> {
                let path = dir.join(file);
                let name = path.display().to_string();
                let f = PolicyFile::load(&path).with_context(|| format!("loading {name}"))?;
                let p = agent::AnyPolicy::from_file(&f, &name)?;
                verdict_of(plan, &cfg, &p, f.beta)
            };
            let verdict = if c.baseline {
                None
            } else {
                Some(verdict_in("policy.bin")?)
            };
            let carried = if dir.join("carried.bin").exists() {
                Some(verdict_in("carried.bin")?)
            } else {
                None
            };
            v.push(RunOutcome {
                seed: cfg.seed,
                rewards: rows.iter().map(|e| e.reward).collect(),
                seconds,
                stages: None,
                target_from,
                verdict,
                carried,
            });
        }
        results.push(v);
    }
    Ok(results)
}
