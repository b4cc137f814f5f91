//! `coordinator train`: a learning run with the in-process engine, through the one run
//! loop ([`crate::run_loop`]); IGAPS runs its stages there too.

pub use crate::checkpoint::restore_engine;
use crate::checkpoint::Checkpoint;
use crate::curve::CurveMark;
use crate::engine::{Engine, EpisodeResult};
use crate::igaps::StagePlan;
use crate::output::{curve_csv, RunDir};
use crate::run_loop::{open_curve, run_loop, Episodes, Progress, Resumed};
pub use crate::run_loop::{progress_bar, smoothed, stop_flag, CheckpointOptions, Summary};
use anyhow::{bail, Result};
use shared::config::RunConfig;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// Runs `cfg` to the end in-process, calling `each` after every episode.
pub fn run_engine(
    cfg: &RunConfig,
    mut each: impl FnMut(&EpisodeResult, &[EpisodeResult]),
) -> Result<(Engine, Vec<EpisodeResult>)> {
    let mut engine = Engine::new(cfg)?;
    let mut rows = Vec::with_capacity(cfg.episodes as usize);
    for _ in 0..cfg.episodes {
        let r = engine.run_episode();
        rows.push(r);
        each(&r, &rows);
    }
    Ok((engine, rows))
}

/// Writes the outputs of a finished run: `curve.csv`, `run.toml`, `timings.csv` and the
/// policies.
pub fn write_outputs(
    dir: &RunDir,
    cfg: &RunConfig,
    engine: &Engine,
    rows: &[EpisodeResult],
    seconds: f64,
) -> Result<()> {
    dir.write("curve.csv", curve_csv(rows).as_bytes())?;
    dir.write("run.toml", cfg.to_toml().as_bytes())?;
    dir.write(
        "timings.csv",
        crate::output::timings_csv(seconds, rows.len()).as_bytes(),
    )?;
    write_policies(dir, cfg, engine, rows)
}

/// Writes the engine's learned policies: `policy.bin` (the pooled one, or module 0's) and,
/// for independent learners, `policies/module-<id>.bin`.
pub fn write_policies(
    dir: &RunDir,
    cfg: &RunConfig,
    engine: &Engine,
    rows: &[EpisodeResult],
) -> Result<()> {
    let beta = engine.beta_at(engine.episode.saturating_sub(1));
    let note = format!(
        "{} seed {} episodes {}",
        cfg.algorithm.name(),
        cfg.seed,
        rows.len()
    );
    dir.write(
        "policy.bin",
        &engine.policy_of(0).to_file(beta, &note).to_bytes(),
    )?;
    if !cfg.learning.shares_one_policy() {
        for id in 0..engine.modules() {
            dir.write(
                &format!("policies/module-{id}.bin"),
                &engine.policy_of(id).to_file(beta, &note).to_bytes(),
            )?;
        }
    }
    Ok(())
}

/// The engine's state as a checkpoint, after the episodes of the curve at `curve`.
pub fn engine_checkpoint(cfg: &RunConfig, engine: &Engine, curve: CurveMark) -> Checkpoint {
    let beta = engine.beta_at(engine.episode.saturating_sub(1));
    let note = format!("checkpoint after {} episodes", engine.episode);
    let (module_rngs, world_rng) = engine.rng_states();
    let policies = engine
        .learners
        .iter()
        .map(|l| l.policy.to_file(beta, &note).to_bytes())
        .collect();
    Checkpoint::after(cfg, curve, policies, module_rngs, world_rng)
}

/// `coordinator train`.
pub fn train(cfg: &RunConfig, dir: &RunDir) -> Result<Summary> {
    train_with(cfg, dir, &CheckpointOptions::default())
}

/// The in-process engine as the run loop's [`Episodes`]: the engine of the stage under
/// way (IGAPS builds each stage's from the one before).
pub struct EngineRun {
    cfg: RunConfig,
    pub engine: Engine,
    stop: Arc<AtomicBool>,
}

impl EngineRun {
    pub fn new(cfg: &RunConfig, engine: Engine, stop: Arc<AtomicBool>) -> EngineRun {
        EngineRun {
            cfg: cfg.clone(),
            engine,
            stop,
        }
    }
}

impl Episodes for EngineRun {
    fn episode(&mut self, _e: u32, _beta: f64) -> Result<(EpisodeResult, String)> {
        Ok((self.engine.run_episode(), String::new()))
    }

    fn enter_stage(&mut self, plan: &StagePlan, k: usize, used: u32, _beta: f64) -> Result<()> {
        let policies: Vec<agent::AnyPolicy> = self
            .engine
            .learners
            .iter()
            .map(|l| l.policy.clone())
            .collect();
        self.engine = crate::igaps::stage_engine(plan, k, Some(&policies), used)?;
        Ok(())
    }

    fn interrupted(&mut self) -> bool {
        self.stop.load(Ordering::SeqCst)
    }

    fn checkpoint(&mut self, curve: CurveMark) -> Result<Option<Checkpoint>> {
        Ok(Some(engine_checkpoint(&self.cfg, &self.engine, curve)))
    }

    fn save_policies(&mut self, dir: &RunDir, rows: &[EpisodeResult]) -> Result<()> {
        write_policies(dir, &self.cfg, &self.engine, rows)
    }
}

/// `coordinator train` with checkpoints: every `ck.every` episodes, at the end and at a
/// clean stop (Ctrl-C); with `ck.resume`, continues from `dir`'s checkpoint. IGAPS runs
/// stage after stage (`stages.csv`; a resumed run finds its stage from the curve).
pub fn train_with(cfg: &RunConfig, dir: &RunDir, ck: &CheckpointOptions) -> Result<Summary> {
    if ck.resume && cfg.reward.baseline != 0.0 {
        bail!(
            "--resume: a checkpoint does not hold the reward baseline's running means \
             (run.toml field `reward.baseline`); rerun from the start"
        );
    }
    let plan = if agent::learners::of(cfg.algorithm).staged() {
        Some(StagePlan::of(cfg)?)
    } else {
        None
    };
    let resumed = if ck.resume {
        let r = Resumed::load(dir)?;
        tracing::info!(
            episodes_done = r.ck.episodes_done,
            "resumed from {}",
            r.name
        );
        Some(r)
    } else {
        dir.write("run.toml", cfg.to_toml().as_bytes())?;
        None
    };
    // The engine first: it checks the checkpoint against the run, naming the file.
    let engine = match (&plan, &resumed) {
        (Some(_), Some(r)) => crate::igaps::resume_engine(cfg, &r.ck, &r.rows, &r.name)?.engine,
        (Some(plan), None) => crate::igaps::stage_engine(plan, 0, None, 0)?,
        (None, Some(r)) => {
            let mut engine = Engine::new(cfg)?;
            r.ck.expect_run(&cfg.to_toml(), engine.modules(), &r.name)?;
            restore_engine(&mut engine, &r.ck, &r.name)?;
            engine
        }
        (None, None) => Engine::new(cfg)?,
    };
    let curve = open_curve(dir, resumed.as_ref())?;
    let rows = resumed.map(|r| r.rows).unwrap_or_default();
    let (mut p, boundary) = Progress::of(plan.as_ref(), rows)?;
    let mut run = EngineRun::new(cfg, engine, stop_flag());
    if let (Some(plan), true) = (&plan, boundary) {
        // The checkpoint holds the finished stage's learners: the next stage starts now
        // from their tables.
        let beta = cfg.beta.at(p.done(), cfg.episodes);
        run.enter_stage(plan, p.stage, p.done(), beta)?;
    }
    run_loop(
        &mut run,
        cfg,
        plan.as_ref(),
        dir,
        ck,
        cfg.algorithm.name(),
        &mut p,
        curve,
    )
}
