//! Running a plan: every run of every condition on a pool of threads, each run's files
//! written as it ends, with one progress bar.

use super::plan::{Condition, Plan};
use crate::optimum::{detect, Verdict};
use anyhow::{Context, Result};
use learning::engine::{Engine, EpisodeResult};
use learning::igaps::{stages_csv, StageRecord};
use learning::output::{curve_csv, RunDir};
use learning::train::{progress_bar, run_engine};
use shared::config::RunConfig;
use shared::rng::{self, RngCore, Stream};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::Instant;

/// The seed of run `r` of an experiment seeded with `seed`.
pub fn run_seed(seed: u64, r: usize) -> u64 {
    rng::stream(seed, Stream::Aux(r as u64)).next_u64()
}

/// What one run produced.
#[derive(Clone, Debug)]
pub struct RunOutcome {
    pub seed: u64,
    pub rewards: Vec<f64>,
    pub seconds: f64,
    pub stages: Option<Vec<StageRecord>>,
    /// First episode on the target robot (IGAPS: its last stage's first episode; else 0).
    pub target_from: usize,
    /// The local-optimum detector on the run's final policy (`None` for references).
    pub verdict: Option<Verdict>,
    /// IGAPS: the detector on the policy its last stage started from (after that stage's
    /// first episode), on the target robot.
    pub carried: Option<Verdict>,
}

/// The policy an IGAPS run carried onto its target robot: after the first episode there,
/// with that episode's temperature.
pub type Carried = Option<(agent::AnyPolicy, f64)>;

/// What [`execute_carried`] returns: the final engine, every episode, IGAPS's stages and
/// its carried policy.
pub type Executed = (
    Engine,
    Vec<EpisodeResult>,
    Option<Vec<StageRecord>>,
    Carried,
);

/// Runs one configuration to its end, calling `tick` after every episode.
pub fn execute(
    cfg: &RunConfig,
    tick: impl FnMut(),
) -> Result<(Engine, Vec<EpisodeResult>, Option<Vec<StageRecord>>)> {
    let (e, rows, stages, _) = execute_carried(cfg, tick)?;
    Ok((e, rows, stages))
}

/// [`execute`], also returning, for IGAPS, the policy carried onto the target robot.
pub fn execute_carried(cfg: &RunConfig, mut tick: impl FnMut()) -> Result<Executed> {
    if agent::learners::of(cfg.algorithm).staged() {
        let target = world::format::initial_lattice(&cfg.robot)?.module_count() as u32;
        let mut carried: Carried = None;
        let r = learning::igaps::run_igaps_from(cfg, None, |engine, rows| {
            if carried.is_none() && engine.modules() == target {
                let e = engine.episode.saturating_sub(1);
                carried = Some((engine.policy_of(0).clone(), engine.beta_at(e)));
            }
            let _ = rows;
            tick();
            true
        })?;
        Ok((r.engine, r.rows, Some(r.stages), carried))
    } else {
        let (e, rows) = run_engine(cfg, |_, _| tick())?;
        Ok((e, rows, None, None))
    }
}

/// The detector on a run's final `policy` (at temperature `beta`), from its target robot.
pub fn verdict_of(
    plan: &Plan,
    cfg: &RunConfig,
    policy: &agent::AnyPolicy,
    beta: f64,
) -> Result<Verdict> {
    let initial = world::format::initial_lattice(&cfg.robot)?;
    Ok(detect(
        policy,
        &initial,
        cfg.steps,
        beta,
        cfg.seed,
        &plan.detector,
    ))
}

struct Task {
    /// Index into conditions, then baselines.
    cond: usize,
    run: usize,
    cost: f64,
}

/// The conditions then the references of `plan`, with how many runs each has.
pub fn all_conditions(plan: &Plan) -> Vec<(&Condition, usize)> {
    plan.conditions
        .iter()
        .map(|c| (c, plan.runs))
        .chain(plan.baselines.iter().map(|c| (c, 1)))
        .collect()
}

/// Runs every run of `plan` on `jobs` threads, writing each run's files under `out`.
/// Returns, per condition (then per baseline), its runs' outcomes.
pub fn execute_plan(
    plan: &Plan,
    out: &std::path::Path,
    jobs: usize,
    show_progress: bool,
) -> Result<Vec<Vec<RunOutcome>>> {
    let all = all_conditions(plan);
    let mut tasks = Vec::new();
    for (ci, (c, runs)) in all.iter().enumerate() {
        for r in 0..*runs {
            let cost = f64::from(c.cfg.episodes)
                * f64::from(c.modules)
                * agent::learners::of(c.cfg.algorithm).relative_cost();
            tasks.push(Task {
                cond: ci,
                run: r,
                cost,
            });
        }
    }
    // Longest first, for a balanced finish.
    tasks.sort_by(|a, b| b.cost.total_cmp(&a.cost));
    let total: u64 = tasks
        .iter()
        .map(|t| u64::from(all[t.cond].0.cfg.episodes))
        .sum();
    let pb = progress_bar(total, plan.name.name());
    if !show_progress {
        pb.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    pb.set_message(format!("{} runs on {jobs} threads", tasks.len()));
    let next = AtomicUsize::new(0);
    let stop = AtomicBool::new(false);
    let results: Mutex<Vec<Vec<Option<RunOutcome>>>> =
        Mutex::new(all.iter().map(|(_, runs)| vec![None; *runs]).collect());
    let failure: Mutex<Option<anyhow::Error>> = Mutex::new(None);
    std::thread::scope(|s| {
        for _ in 0..jobs.max(1) {
            s.spawn(|| loop {
                if stop.load(Ordering::Relaxed) {
                    return;
                }
                let i = next.fetch_add(1, Ordering::Relaxed);
                let Some(task) = tasks.get(i) else { return };
                let c = all[task.cond].0;
                match run_task(plan, c, task.run, out, &pb) {
                    Ok(o) => {
                        if let Ok(mut r) = results.lock() {
                            r[task.cond][task.run] = Some(o);
                        }
                    }
                    Err(e) => {
                        stop.store(true, Ordering::Relaxed);
                        if let Ok(mut f) = failure.lock() {
                            f.get_or_insert(
                                e.context(format!("condition {} run {}", c.key, task.run)),
                            );
                        }
                        return;
                    }
                }
            });
        }
    });
    pb.finish_and_clear();
    if let Some(e) = failure.into_inner().ok().flatten() {
        return Err(e);
    }
    let results = results
        .into_inner()
        .map_err(|_| anyhow::anyhow!("a worker thread panicked"))?;
    results
        .into_iter()
        .enumerate()
        .map(|(ci, rs)| {
            rs.into_iter()
                .collect::<Option<Vec<_>>>()
                .with_context(|| format!("condition {}: a run is missing", all[ci].0.key))
        })
        .collect()
}

/// The seed of run `r` of condition `c`.
pub fn seed_of(plan: &Plan, c: &Condition, r: usize) -> u64 {
    if c.baseline {
        run_seed(plan.seed, 1_000_000 + r)
    } else {
        run_seed(plan.seed, r)
    }
}

fn run_task(
    plan: &Plan,
    c: &Condition,
    r: usize,
    out: &std::path::Path,
    pb: &indicatif::ProgressBar,
) -> Result<RunOutcome> {
    let mut cfg = c.cfg.clone();
    cfg.seed = seed_of(plan, c, r);
    let t0 = Instant::now();
    let mut pending = 0u64;
    let (engine, rows, stages, carried) = execute_carried(&cfg, || {
        pending += 1;
        if pending == 64 {
            pb.inc(pending);
            pending = 0;
        }
    })?;
    pb.inc(pending);
    let seconds = t0.elapsed().as_secs_f64();
    let dir = RunDir::create(&out.join(&c.key).join(format!("run-{r:02}")))?;
    if c.baseline {
        dir.write("curve.csv", curve_csv(&rows).as_bytes())?;
        dir.write("run.toml", cfg.to_toml().as_bytes())?;
    } else {
        learning::train::write_outputs(&dir, &cfg, &engine, &rows, seconds)?;
    }
    if let Some(st) = &stages {
        dir.write("stages.csv", stages_csv(st).as_bytes())?;
    }
    if cfg.learning == shared::config::Learning::Agreement {
        let text = super::agreement::messages_txt(&engine, cfg.episodes);
        dir.write("messages.txt", text.as_bytes())?;
    }
    let carried = match carried {
        Some((p, beta)) if !c.baseline => {
            dir.write(
                "carried.bin",
                &p.to_file(beta, "the policy IGAPS carried onto the target robot")
                    .to_bytes(),
            )?;
            Some(verdict_of(plan, &cfg, &p, beta)?)
        }
        _ => None,
    };
    let verdict = if c.baseline {
        None
    } else {
        let beta = engine.beta_at(engine.episode.saturating_sub(1));
        Some(verdict_of(plan, &cfg, engine.policy_of(0), beta)?)
    };
    let rewards: Vec<f64> = rows.iter().map(|e| e.reward).collect();
    let target_from = stages
        .as_ref()
        .and_then(|st| st.last())
        .map_or(0, |s| s.first_episode as usize);
    Ok(RunOutcome {
        seed: cfg.seed,
        rewards,
        seconds,
        stages,
        target_from,
        verdict,
        carried,
    })
}
