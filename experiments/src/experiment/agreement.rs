//! `coordinator experiment agreement` (issue 15): learning without a centre. At each robot
//! size: pooled learning (the centralized reference), independent learning (no sharing),
//! and learning by agreement with K rounds, sharing the reward only or the reward and the
//! experience. Every run of an agreement condition records the agreement messages its
//! modules sent (`messages.txt`); `agreement-messages.csv` gives their mean per module and
//! episode by condition, the cost side of "as fast as the centralized implementation".

use super::plan::{base, baselines_for, condition, modules_spec, Condition, Plan};
use anyhow::{Context, Result};
use learning::engine::Engine;
use learning::output::RunDir;
use learning::table::{self, Fixed};
use serde::Serialize;
use shared::config::{AgreementShare, AgreementSpec, Algorithm, Learning, RunConfig};
use shared::ObservationModel;
use std::fmt::Write as _;
use std::path::Path;

/// The label of the reference condition (the tests compare every other one with it).
pub const POOLED: &str = "pooled";

/// Agreement rounds tried sharing experience, and sharing the reward only.
pub const EXPERIENCE_ROUNDS: [u32; 4] = [1, 4, 16, 64];
pub const REWARD_ROUNDS: [u32; 2] = [4, 16];

/// The conditions and baselines at each of `modules`.
pub fn conditions(modules: &[u32], episodes: u32) -> (Vec<Condition>, Vec<Condition>) {
    let moore = ObservationModel::Moore2;
    let mut conditions = Vec::new();
    let mut baselines = Vec::new();
    for &n in modules {
        let g = format!("{n} modules");
        let gaps = |learning: Learning, agreement: Option<AgreementSpec>| -> RunConfig {
            let mut c = base(Algorithm::Gaps, modules_spec(n), moore, episodes);
            c.learning = learning;
            c.agreement = agreement;
            c
        };
        conditions.push(condition(
            format!("pooled-{n}"),
            POOLED,
            &g,
            n,
            gaps(Learning::Pooled, None),
        ));
        conditions.push(condition(
            format!("independent-{n}"),
            "independent",
            &g,
            n,
            gaps(Learning::Independent, None),
        ));
        for (share, tag, rounds) in [
            (AgreementShare::Reward, "reward", &REWARD_ROUNDS[..]),
            (
                AgreementShare::Experience,
                "experience",
                &EXPERIENCE_ROUNDS[..],
            ),
        ] {
            for &k in rounds {
                let spec = AgreementSpec { rounds: k, share };
                conditions.push(condition(
                    format!("agree-{tag}-k{k}-{n}"),
                    &format!("agreement {tag} K={k}"),
                    &g,
                    n,
                    gaps(Learning::Agreement, Some(spec)),
                ));
            }
        }
        baselines.extend(baselines_for(&n.to_string(), &g, n, modules_spec(n), moore));
    }
    (conditions, baselines)
}

/// A run's `messages.txt`: its agreement messages per module and episode.
pub fn messages_txt(engine: &Engine, episodes: u32) -> String {
    let per = engine.agreement_messages_total as f64
        / (f64::from(episodes.max(1)) * f64::from(engine.modules().max(1)));
    format!(
        "agreement_messages_total,{}\nmessages_per_module_per_episode,{per}\n",
        engine.agreement_messages_total
    )
}

/// A row of `agreement-messages.csv`.
#[derive(Default, Serialize)]
struct MessagesRow<'a> {
    condition: &'a str,
    label: &'a str,
    modules: u32,
    runs: usize,
    messages_per_module_per_episode: Fixed<3>,
}

/// `agreement-messages.csv`: per condition, the mean over its runs of the agreement
/// messages per module and episode (0 for pooled and independent learning, whose
/// modules send none to each other; pooled learning's centre gets one message and sends
/// two per module and episode). Returns the table as text for `experiment.txt`.
pub fn report_messages(plan: &Plan, out: &Path) -> Result<String> {
    let mut rows = Vec::new();
    let mut text = String::from("\nagreement messages per module per episode (mean over runs):\n");
    for c in &plan.conditions {
        let mut v = Vec::new();
        if c.cfg.learning == Learning::Agreement {
            for r in 0..plan.runs {
                let p = out.join(&c.key).join(format!("run-{r:02}/messages.txt"));
                let t = std::fs::read_to_string(&p)
                    .with_context(|| format!("reading {}", p.display()))?;
                let x = t
                    .lines()
                    .find_map(|l| l.strip_prefix("messages_per_module_per_episode,"))
                    .and_then(|x| x.parse::<f64>().ok())
                    .with_context(|| {
                        format!("{}: no messages_per_module_per_episode", p.display())
                    })?;
                v.push(x);
            }
        }
        let mean = if v.is_empty() {
            0.0
        } else {
            v.iter().sum::<f64>() / v.len() as f64
        };
        rows.push(MessagesRow {
            condition: &c.key,
            label: &c.label,
            modules: c.modules,
            runs: v.len(),
            messages_per_module_per_episode: Fixed(mean),
        });
        let _ = writeln!(
            text,
            "  {:>3} modules  {:<28} {mean:8.2}",
            c.modules, c.label
        );
    }
    let csv = table::to_bytes(rows).context("writing agreement-messages.csv")?;
    RunDir::create(out)?.write("agreement-messages.csv", &csv)?;
    Ok(text)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_plan_has_pooled_independent_and_each_agreement_at_each_size() {
        let (c, b) = conditions(&[6, 20], 100);
        let per = 2 + EXPERIENCE_ROUNDS.len() + REWARD_ROUNDS.len();
        assert_eq!(c.len(), 2 * per);
        assert_eq!(b.len(), 4);
        for x in &c {
            x.cfg.validate().expect("valid");
            assert_eq!(
                x.cfg.learning == Learning::Agreement,
                x.cfg.agreement.is_some()
            );
        }
        assert!(c.iter().any(|x| x.key == "agree-experience-k64-20"));
    }
}
