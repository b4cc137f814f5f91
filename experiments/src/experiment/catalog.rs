//! The experiments there are: each one's conditions and references, built from the
//! pieces of `plan.rs` and the plans of `agreement.rs` and `remedies.rs`.

use super::args::ExperimentName;
use super::plan::*;
use crate::convergence::ConvergenceRule;
use crate::optimum::DetectorRule;
use anyhow::{bail, Context, Result};
use shared::config::{Algorithm, BetaSchedule, RobotSpec, RunConfig};
use shared::ObservationModel;

/// The conditions of an experiment.
pub fn plan(
    name: ExperimentName,
    runs: usize,
    episodes: u32,
    seed: u64,
    modules: &[u32],
    opts: &PlanOptions,
) -> Result<Plan> {
    let mut conditions = Vec::new();
    let mut baselines = Vec::new();
    let mut reference = None;
    let moore = ObservationModel::Moore2;
    let schedules: Vec<BetaSchedule> = opts
        .schedules
        .iter()
        .map(|s| parse_schedule(s))
        .collect::<Result<_>>()
        .context("--schedules")?;
    let first_schedule = schedules
        .first()
        .copied()
        .unwrap_or(parse_schedule(REGIME)?);
    for &n in modules {
        if n < 2 {
            bail!("--modules: {n} is too small (IGAPS starts from 2 modules)");
        }
    }
    match name {
        ExperimentName::Fig2a | ExperimentName::Fig2b | ExperimentName::Large => {
            for &n in modules {
                let g = format!("{n} modules");
                conditions.push(condition(
                    format!("gaps-{n}"),
                    "GAPS",
                    &g,
                    n,
                    base(Algorithm::Gaps, modules_spec(n), moore, episodes),
                ));
                let mut ig = base(Algorithm::Igaps, modules_spec(n), moore, episodes);
                ig.igaps = Some(experiment_igaps(n, episodes));
                conditions.push(condition(format!("igaps-{n}"), "IGAPS", &g, n, ig));
                let ll = base(Algorithm::Llgaps, modules_spec(n), moore, episodes);
                conditions.push(condition(
                    format!("llgaps-{n}"),
                    "LLGAPS (144 features)",
                    &g,
                    n,
                    ll,
                ));
                baselines.extend(baselines_for(&n.to_string(), &g, n, modules_spec(n), moore));
            }
        }
        ExperimentName::Regime => {
            reference = Some("GAPS".to_string());
            let schedules = if schedules.is_empty() {
                REGIME_SCHEDULES
                    .iter()
                    .map(|s| parse_schedule(s))
                    .collect::<Result<Vec<_>>>()?
            } else {
                schedules.clone()
            };
            for &n in modules {
                for b in &schedules {
                    let sname = schedule_name(b);
                    let g = format!("{n} modules, beta {sname}");
                    let with = |mut c: RunConfig| {
                        c.beta = *b;
                        c
                    };
                    let key = |a: &str| format!("{a}-{n}-{sname}");
                    conditions.push(condition(
                        key("gaps"),
                        "GAPS",
                        &g,
                        n,
                        with(base(Algorithm::Gaps, modules_spec(n), moore, episodes)),
                    ));
                    let mut ig = base(Algorithm::Igaps, modules_spec(n), moore, episodes);
                    ig.igaps = Some(experiment_igaps(n, episodes));
                    conditions.push(condition(key("igaps"), "IGAPS", &g, n, with(ig)));
                    conditions.push(condition(
                        key("llgaps"),
                        "LLGAPS moore2-144",
                        &g,
                        n,
                        with(llgaps_with("moore2-144", modules_spec(n), episodes)),
                    ));
                    conditions.push(condition(
                        key("llcells"),
                        "LLGAPS moore2-cells-144",
                        &g,
                        n,
                        with(llgaps_with("moore2-cells-144", modules_spec(n), episodes)),
                    ));
                }
                baselines.extend(baselines_for(
                    &n.to_string(),
                    &format!("{n} modules"),
                    n,
                    modules_spec(n),
                    moore,
                ));
            }
        }
        ExperimentName::Igaps => {
            reference = Some("GAPS".to_string());
            let sname = schedule_name(&first_schedule);
            for &n in modules {
                let g = format!("{n} modules, beta {sname}");
                let mut gaps = base(Algorithm::Gaps, modules_spec(n), moore, episodes);
                gaps.beta = first_schedule;
                conditions.push(condition(format!("gaps-{n}"), "GAPS", &g, n, gaps));
                for (key, label, sched) in igaps_variants(n, episodes) {
                    let mut ig = base(Algorithm::Igaps, modules_spec(n), moore, episodes);
                    ig.beta = first_schedule;
                    ig.igaps = Some(sched);
                    conditions.push(condition(format!("{key}-{n}"), label, &g, n, ig));
                }
                baselines.extend(baselines_for(
                    &n.to_string(),
                    &format!("{n} modules"),
                    n,
                    modules_spec(n),
                    moore,
                ));
            }
        }
        ExperimentName::Alpha => {
            let features = opts.features.clone().unwrap_or("moore2-cells-144".into());
            if agent::features::by_name(&features).is_none() {
                bail!("--features: unknown feature set {features:?}");
            }
            let alphas = if opts.alphas.is_empty() {
                vec![0.002, 0.005, 0.01, 0.02]
            } else {
                opts.alphas.clone()
            };
            let sname = schedule_name(&first_schedule);
            for &n in modules {
                let g = format!("{n} modules, beta {sname}");
                for &a in &alphas {
                    let mut c = llgaps_with(&features, modules_spec(n), episodes);
                    c.alpha = a;
                    c.beta = first_schedule;
                    conditions.push(condition(
                        format!("{features}-{n}-a{a}"),
                        &format!("LLGAPS {features} alpha {a}"),
                        &g,
                        n,
                        c,
                    ));
                }
                baselines.extend(baselines_for(
                    &n.to_string(),
                    &format!("{n} modules"),
                    n,
                    modules_spec(n),
                    moore,
                ));
            }
        }
        ExperimentName::Async => {
            use shared::config::Execution;
            for &n in modules {
                let g = format!("{n} modules");
                for (exec, tag) in [(Execution::Sync, "sync"), (Execution::Async, "async")] {
                    let with = |mut c: RunConfig| {
                        c.execution = exec;
                        if exec == Execution::Async {
                            c.async_spec = Some(Default::default());
                        }
                        c
                    };
                    let gaps = with(base(Algorithm::Gaps, modules_spec(n), moore, episodes));
                    conditions.push(condition(
                        format!("gaps-{tag}-{n}"),
                        &format!("GAPS table, {tag}"),
                        &g,
                        n,
                        gaps,
                    ));
                    let ll = with(base(Algorithm::Llgaps, modules_spec(n), moore, episodes));
                    conditions.push(condition(
                        format!("llgaps144-{tag}-{n}"),
                        &format!("LLGAPS 144, {tag}"),
                        &g,
                        n,
                        ll,
                    ));
                    // The seeds' asynchronous policy: von Neumann, 11 actions, 220 features;
                    // about two active features per pair, so the table's alpha suits it.
                    let mut v = with(base(
                        Algorithm::Llgaps,
                        modules_spec(n),
                        ObservationModel::VonNeumann,
                        episodes,
                    ));
                    v.actions = shared::ActionSet::Async11;
                    v.features = Some("vonneumann-220".into());
                    v.alpha = learning::args::default_alpha(&v);
                    conditions.push(condition(
                        format!("vn220-{tag}-{n}"),
                        &format!("LLGAPS 220 (vN, 11 actions), {tag}"),
                        &g,
                        n,
                        v,
                    ));
                }
                baselines.extend(baselines_for(&n.to_string(), &g, n, modules_spec(n), moore));
            }
        }
        ExperimentName::Remedies => {
            let (c, b) = super::remedies::conditions(modules, episodes);
            conditions.extend(c);
            baselines.extend(b);
            reference = Some(super::remedies::ROBOT_REWARD.to_string());
        }
        ExperimentName::Agreement => {
            let (c, b) = super::agreement::conditions(modules, episodes);
            conditions.extend(c);
            baselines.extend(b);
            reference = Some(super::agreement::POOLED.to_string());
        }
        ExperimentName::Obstacles => {
            for (terrain, text) in TERRAINS {
                let file = format!("world/terrains/{terrain}.txt");
                let lattice = world::parse_lattice(text, &file)
                    .with_context(|| format!("terrain {terrain}"))?;
                let n = lattice.module_count() as u32;
                let spec = RobotSpec {
                    modules: None,
                    lattice: Some(text.to_string()),
                    lattice_file: Some(file),
                };
                let obs = ObservationModel::Moore3;
                let g = format!("{terrain} ({n} modules)");
                let gaps = base(Algorithm::Gaps, spec.clone(), obs, episodes);
                conditions.push(condition(
                    format!("gaps-{terrain}"),
                    "GAPS (table, 59,049 parameters)",
                    &g,
                    n,
                    gaps,
                ));
                let ll = base(Algorithm::Llgaps, spec.clone(), obs, episodes);
                conditions.push(condition(
                    format!("llgaps-{terrain}"),
                    "LLGAPS (moore3-288 features)",
                    &g,
                    n,
                    ll,
                ));
                baselines.extend(baselines_for(terrain, &g, n, spec, obs));
            }
        }
    }
    for c in conditions.iter().chain(&baselines) {
        c.cfg
            .validate()
            .with_context(|| format!("condition {}", c.key))?;
    }
    Ok(Plan {
        name,
        runs,
        episodes,
        seed,
        conditions,
        baselines,
        rule: ConvergenceRule::default(),
        detector: DetectorRule::default(),
        level: if name == ExperimentName::Remedies {
            0.5
        } else {
            0.6
        },
        level_of: if name == ExperimentName::Remedies {
            super::remedies::REFERENCE.to_string()
        } else {
            HANDCODED.to_string()
        },
        reference,
        // (the caller may change `level`)
    })
}
