//! IGAPS: incremental GAPS, stage by stage from a small robot up to the target size.
//!
//! # Stage rule (also docs/MODEL.md, "IGAPS stages")
//!
//! The schedule is `cfg.igaps` ([`IgapsSchedule`]); without one, the defaults of
//! `learning::args` (stages of 2, 4, 6, ... modules up to the target).
//!
//! - **Sizes.** Stage k runs a robot of `sizes[k]` modules; the last size must be the
//!   target robot's. With `modules = N` the stage robot is the compact rectangle of
//!   `sizes[k]` modules (`world::Lattice::rectangle`, the same shape rule as the target).
//!   With a lattice file, it is the first `sizes[k]` modules of the target in breadth-first
//!   order from module 0 (the south-most of the west-most column), face neighbours taken in
//!   the order N, E, S, W: always a face-connected part of the target, on the same
//!   obstacles.
//! - **Parameters carry over.** Stage 0 starts from theta = 0; every later stage starts
//!   from the parameters the previous stage ended with. With pooled learning that is the
//!   one shared table; with independent learning, module i of the new stage starts from
//!   module i's table of the previous stage, and a module that did not exist then from the
//!   table of module `i mod (previous size)`.
//! - **When a stage ends.** A stage other than the last ends after the first episode at
//!   which either (a) it has run `max_stage_episodes`, or (b) it has run at least
//!   `max(min_stage_episodes, 2 * plateau_window)` episodes and its reward has reached a
//!   plateau: with `m_last` the mean reward of its last `plateau_window` episodes and
//!   `m_prev` the mean of the `plateau_window` before them,
//!   `m_last - m_prev <= plateau_tolerance * max(|m_prev|, 1)` (the smoothed reward has
//!   not improved by more than the tolerance, relative, with a floor of one cell so that a
//!   reward near zero does not make the test meaningless). A stage also never takes so
//!   many episodes that a later stage would get none.
//! - **The last stage** (the target size) runs every episode left: episodes are counted
//!   across all stages, and the run has exactly `cfg.episodes` of them, numbered
//!   0..episodes in `curve.csv` (the `modules` column tells the stage), so IGAPS's
//!   convergence time is comparable with GAPS's.
//! - **Temperature.** beta follows `cfg.beta`'s schedule over the run's total episodes, at
//!   the run's global episode number (not restarted per stage); with
//!   `igaps.restart_temperature` it starts again at each stage, over the most episodes
//!   that stage may take ([`StagePlan::budget`]).
//! - **Randomness.** Stage 0 uses the run's seed (so a one-stage IGAPS run is exactly the
//!   GAPS run with that seed); stage k > 0 uses the seed drawn from
//!   `shared::rng::stream(seed, Stream::Aux(STAGE_STREAM + k))`.

use crate::checkpoint::Checkpoint;
use crate::engine::{Engine, EngineError, EpisodeResult};
use crate::output::mean_reward;
use agent::{AnyPolicy, Learner};
use serde::{Deserialize, Serialize};
use shared::config::{IgapsSchedule, Learning, RunConfig, StagePlacement};
use shared::rng::{self, RngCore, Stream};
use std::collections::VecDeque;
use world::{Lattice, Pos};

/// Tag of the auxiliary streams that seed stages after the first.
pub const STAGE_STREAM: u64 = 0x1_6A95_0000;

#[derive(Debug, thiserror::Error)]
pub enum IgapsError {
    #[error(transparent)]
    Engine(#[from] EngineError),
    #[error("field `igaps.sizes`: the last stage has {last} modules, the robot has {target}")]
    LastStage { last: u32, target: u32 },
    #[error("field `igaps.sizes`: stage of {size} modules is larger than the robot ({target})")]
    StageTooLarge { size: u32, target: u32 },
    #[error("field `igaps.sizes`: must be non-empty and increasing, got {0:?}")]
    BadSizes(Vec<u32>),
    #[error("the curve does not follow the IGAPS plan: {0}")]
    Curve(#[from] OffPlan),
}

/// A curve's row that the IGAPS plan does not have: its robot is not the stage's.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("episode {episode}: {modules} modules, the IGAPS plan has {planned} in stage {stage}")]
pub struct OffPlan {
    pub episode: u32,
    pub modules: u32,
    pub planned: u32,
    pub stage: usize,
}

/// Why a stage ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StageEnd {
    /// Its reward reached a plateau.
    Plateau,
    /// It ran `max_stage_episodes` (or as many as it could leave the later stages).
    MaxEpisodes,
    /// The last stage: ran every episode left.
    Final,
}

impl StageEnd {
    pub const fn name(self) -> &'static str {
        match self {
            StageEnd::Plateau => "plateau",
            StageEnd::MaxEpisodes => "max_episodes",
            StageEnd::Final => "final",
        }
    }
}

/// What one stage did.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StageRecord {
    pub stage: usize,
    pub modules: u32,
    pub first_episode: u32,
    pub episodes: u32,
    pub end: StageEnd,
    /// Mean reward of the stage's last `plateau_window` episodes.
    pub final_mean: f64,
}

impl StageRecord {
    /// Logs the stage's end.
    pub fn log(&self) {
        tracing::info!(
            stage = self.stage,
            modules = self.modules,
            first_episode = self.first_episode,
            episodes = self.episodes,
            end = self.end.name(),
            final_mean = self.final_mean,
            "IGAPS stage done"
        );
    }
}

/// A row of `stages.csv`: a [`StageRecord`] (its `final_mean` as `{}` prints it).
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct StageLine {
    pub stage: usize,
    pub modules: u32,
    pub first_episode: u32,
    pub episodes: u32,
    pub end: String,
    #[serde(serialize_with = "crate::table::shortest")]
    pub final_mean: f64,
}

impl From<&StageRecord> for StageLine {
    fn from(r: &StageRecord) -> StageLine {
        StageLine {
            stage: r.stage,
            modules: r.modules,
            first_episode: r.first_episode,
            episodes: r.episodes,
            end: r.end.name().to_string(),
            final_mean: r.final_mean,
        }
    }
}

/// `stages.csv`'s text.
pub fn stages_csv(stages: &[StageRecord]) -> String {
    // Into memory, of numbers and our own words: nothing fails.
    crate::table::to_string(stages.iter().map(StageLine::from)).unwrap_or_default()
}

/// The stages of the `stages.csv` at `path`.
pub fn read_stages(path: &std::path::Path) -> anyhow::Result<Vec<StageLine>> {
    use anyhow::Context as _;
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    Ok(crate::table::from_bytes(
        &bytes,
        &path.display().to_string(),
    )?)
}

/// The schedule in force for `cfg`: its own, or the defaults for its robot.
pub fn schedule_of(cfg: &RunConfig, target: u32) -> IgapsSchedule {
    cfg.igaps.clone().unwrap_or_else(|| {
        crate::args::default_igaps(cfg.episodes, crate::args::default_stage_sizes(target))
    })
}

/// The robot of a stage of `size` modules (see the module doc), laid out compactly.
pub fn stage_lattice(cfg: &RunConfig, target: &Lattice, size: u32) -> Lattice {
    stage_lattice_placed(cfg, target, size, StagePlacement::Compact)
}

/// The robot of a stage of `size` modules laid out by `placement`: compact (the module
/// doc), or the target's first (`Front`, `Top`) or last (`Back`) `size` modules in order
/// of x then y (`Front`, `Back`) or y then x (`Top`). When that part of a lattice file's
/// target is not face-connected, the compact (breadth-first) part is used.
pub fn stage_lattice_placed(
    cfg: &RunConfig,
    target: &Lattice,
    size: u32,
    placement: StagePlacement,
) -> Lattice {
    let n = target.module_count();
    let size = (size as usize).min(n);
    if placement != StagePlacement::Compact && size < n {
        let mut p = target.positions().to_vec();
        match placement {
            StagePlacement::Top => p.sort_by_key(|q| (q.y, q.x)),
            _ => p.sort_by_key(|q| (q.x, q.y)),
        }
        let part: Vec<Pos> = if placement == StagePlacement::Back {
            p[n - size..].to_vec()
        } else {
            p[..size].to_vec()
        };
        let mut part = part;
        part.sort();
        let l = Lattice::new(part, target.obstacles().to_vec());
        if l.is_connected() {
            return l;
        }
    }
    if cfg.robot.lattice.is_none() {
        return Lattice::rectangle(size as u32);
    }
    if size == n {
        return target.clone();
    }
    let positions = target.positions();
    let occupied: std::collections::HashSet<Pos> = positions.iter().copied().collect();
    let mut chosen: Vec<Pos> = Vec::with_capacity(size);
    let mut seen: std::collections::HashSet<Pos> = std::collections::HashSet::new();
    let mut queue = VecDeque::new();
    queue.push_back(positions[0]);
    seen.insert(positions[0]);
    while let Some(p) = queue.pop_front() {
        chosen.push(p);
        if chosen.len() == size {
            break;
        }
        for d in [
            shared::Dir::N,
            shared::Dir::E,
            shared::Dir::S,
            shared::Dir::W,
        ] {
            let q = p.step(d);
            if occupied.contains(&q) && seen.insert(q) {
                queue.push_back(q);
            }
        }
    }
    chosen.sort();
    Lattice::new(chosen, target.obstacles().to_vec())
}

/// The seed of stage `k` of a run seeded with `seed`.
pub fn stage_seed(seed: u64, k: usize) -> u64 {
    if k == 0 {
        seed
    } else {
        rng::stream(seed, Stream::Aux(STAGE_STREAM + k as u64)).next_u64()
    }
}

/// The plateau test of the stage rule on a stage's rows so far.
pub fn plateau(stage_rows: &[EpisodeResult], sched: &IgapsSchedule) -> bool {
    let w = sched.plateau_window.max(1) as usize;
    let e = stage_rows.len();
    if e < (sched.min_stage_episodes as usize).max(2 * w) {
        return false;
    }
    let last = mean_reward(&stage_rows[e - w..]);
    let prev = mean_reward(&stage_rows[e - 2 * w..e - w]);
    last - prev <= sched.plateau_tolerance * prev.abs().max(1.0)
}

/// Checks the schedule against the target robot.
fn check_sizes(sizes: &[u32], target: u32) -> Result<(), IgapsError> {
    if sizes.is_empty() || sizes.windows(2).any(|w| w[0] >= w[1]) || sizes[0] == 0 {
        return Err(IgapsError::BadSizes(sizes.to_vec()));
    }
    if let Some(&s) = sizes.iter().find(|&&s| s > target) {
        return Err(IgapsError::StageTooLarge { size: s, target });
    }
    let last = *sizes.last().unwrap_or(&0);
    if last != target {
        return Err(IgapsError::LastStage { last, target });
    }
    Ok(())
}

/// The stage plan of an IGAPS run: each stage's robot, seed and budget, and when a stage
/// is over. The in-process engine ([`run_igaps`]) and the swarm both follow it, so that
/// they run the same stages, and a resumed run finds where it stood from its curve alone.
#[derive(Clone, Debug)]
pub struct StagePlan {
    cfg: RunConfig,
    target: Lattice,
    pub sched: IgapsSchedule,
}

impl StagePlan {
    /// The plan of `cfg` on its target robot `target`; refuses a bad schedule.
    pub fn new(cfg: &RunConfig, target: Lattice) -> Result<StagePlan, IgapsError> {
        let n = target.module_count() as u32;
        let sched = schedule_of(cfg, n);
        check_sizes(&sched.sizes, n)?;
        Ok(StagePlan {
            cfg: cfg.clone(),
            target,
            sched,
        })
    }

    /// The plan of `cfg` on the robot its configuration describes.
    pub fn of(cfg: &RunConfig) -> Result<StagePlan, IgapsError> {
        let target = world::format::initial_lattice(&cfg.robot).map_err(EngineError::from)?;
        StagePlan::new(cfg, target)
    }

    pub fn stages(&self) -> usize {
        self.sched.sizes.len()
    }

    /// Modules in stage `k`.
    pub fn size(&self, k: usize) -> u32 {
        self.sched.sizes[k]
    }

    pub fn is_last(&self, k: usize) -> bool {
        k + 1 == self.stages()
    }

    /// Stage `k`'s robot.
    pub fn lattice(&self, k: usize) -> Lattice {
        stage_lattice_placed(&self.cfg, &self.target, self.size(k), self.sched.placement)
    }

    /// Stage `k`'s seed.
    pub fn seed(&self, k: usize) -> u64 {
        stage_seed(self.cfg.seed, k)
    }

    /// The most episodes stage `k` may run when `used` episodes came before it.
    pub fn budget(&self, k: usize, used: u32) -> u32 {
        let remaining = self.cfg.episodes.saturating_sub(used);
        if self.is_last(k) {
            remaining
        } else {
            self.sched
                .max_stage_episodes
                .min(remaining.saturating_sub((self.stages() - 1 - k) as u32))
        }
    }

    /// Whether stage `k`, which began after `used` episodes and has run `stage_rows`, is
    /// over, and why.
    pub fn over(&self, k: usize, used: u32, stage_rows: &[EpisodeResult]) -> Option<StageEnd> {
        if !self.is_last(k) && plateau(stage_rows, &self.sched) {
            return Some(StageEnd::Plateau);
        }
        if stage_rows.len() as u32 >= self.budget(k, used) {
            return Some(if self.is_last(k) {
                StageEnd::Final
            } else {
                StageEnd::MaxEpisodes
            });
        }
        None
    }

    /// The record of stage `k`, which began after `first_episode` episodes.
    pub fn record(
        &self,
        k: usize,
        first_episode: u32,
        stage_rows: &[EpisodeResult],
        end: StageEnd,
    ) -> StageRecord {
        let w = self.sched.plateau_window.max(1) as usize;
        StageRecord {
            stage: k,
            modules: self.size(k),
            first_episode,
            episodes: stage_rows.len() as u32,
            end,
            final_mean: mean_reward(&stage_rows[stage_rows.len().saturating_sub(w)..]),
        }
    }

    /// Where a run that has done `rows` stands: the stages it finished and the stage it
    /// is in (`None` when every stage is over). Refuses rows whose `modules` column does
    /// not follow the plan (a curve of another run).
    pub fn position(&self, rows: &[EpisodeResult]) -> Result<Position, OffPlan> {
        let mut done = Vec::new();
        let mut start = 0usize;
        for k in 0..self.stages() {
            let mut len = 0usize;
            let end = loop {
                if let Some(end) = self.over(k, start as u32, &rows[start..start + len]) {
                    break Some(end);
                }
                if start + len == rows.len() {
                    break None;
                }
                let r = &rows[start + len];
                if r.modules != self.size(k) {
                    return Err(OffPlan {
                        episode: r.episode,
                        modules: r.modules,
                        planned: self.size(k),
                        stage: k,
                    });
                }
                len += 1;
            };
            match end {
                Some(end) => {
                    done.push(self.record(k, start as u32, &rows[start..start + len], end));
                    start += len;
                }
                None => {
                    return Ok(Position {
                        done,
                        current: Some((k, start as u32)),
                    })
                }
            }
        }
        Ok(Position {
            done,
            current: None,
        })
    }

    /// Where a run resumes from a checkpoint taken after `rows` (see [`ResumePoint`]).
    pub fn resume_point(&self, rows: &[EpisodeResult]) -> Result<ResumePoint, OffPlan> {
        let pos = self.position(rows)?;
        Ok(match pos.current {
            Some((stage, start)) => ResumePoint {
                boundary: stage > 0 && start as usize == rows.len(),
                done: pos.done,
                stage,
                start,
            },
            // Every stage is over: the run goes on (and ends) in the last one.
            None => {
                let mut done = pos.done;
                let start = done.pop().map_or(0, |r| r.first_episode);
                ResumePoint {
                    done,
                    stage: self.stages() - 1,
                    start,
                    boundary: false,
                }
            }
        })
    }
}

/// Where an IGAPS run resumes from a checkpoint.
#[derive(Clone, Debug, PartialEq)]
pub struct ResumePoint {
    /// The stages finished before the one the run goes on with.
    pub done: Vec<StageRecord>,
    /// The stage the run goes on with, and the episode it began (or begins) at.
    pub stage: usize,
    pub start: u32,
    /// The checkpoint was taken at the episode that ended the previous stage: it holds
    /// that stage's state, and `stage` begins now from that stage's tables.
    pub boundary: bool,
}

impl ResumePoint {
    /// The stage whose state the checkpoint holds, and the episode it began at.
    pub fn state_stage(&self) -> (usize, u32) {
        match self.done.last() {
            Some(prev) if self.boundary => (prev.stage, prev.first_episode),
            _ => (self.stage, self.start),
        }
    }
}

/// Where an IGAPS run stands (see [`StagePlan::position`]).
#[derive(Clone, Debug, PartialEq)]
pub struct Position {
    /// The stages finished.
    pub done: Vec<StageRecord>,
    /// The stage under way and the episode it began at.
    pub current: Option<(usize, u32)>,
}

/// A finished (or stopped) IGAPS run.
pub struct IgapsRun {
    /// The last stage's engine (its learners hold the final policy).
    pub engine: Engine,
    /// Every episode of every stage, numbered across stages.
    pub rows: Vec<EpisodeResult>,
    pub stages: Vec<StageRecord>,
    /// The run stopped early because `each` asked it to.
    pub stopped: bool,
}

/// What module `i` of a new stage starts from, of the policies the previous stage ended
/// with (`prev`: one pooled, or one per module of the previous stage):
/// `prev[i mod prev.len()]`. The engine ([`stage_engine`]) and the swarm both follow it.
pub fn carried<P>(prev: &[P], i: u32) -> &P {
    &prev[i as usize % prev.len()]
}

/// The engine of stage `k`, from the policies the previous stage ended with (`None`:
/// stage 0, the configuration's initial policy); module `i` of the new stage takes
/// [`carried`]`(prev, i)`.
pub fn stage_engine(
    plan: &StagePlan,
    k: usize,
    prev: Option<&[AnyPolicy]>,
    used: u32,
) -> Result<Engine, IgapsError> {
    let cfg = &plan.cfg;
    let mut stage_cfg = cfg.clone();
    stage_cfg.seed = plan.seed(k);
    let lattice = plan.lattice(k);
    let size = plan.size(k) as usize;
    let mut engine = match prev {
        None | Some([]) => {
            let policy = crate::engine::initial_policy(&stage_cfg).map_err(EngineError::from)?;
            Engine::with_policy(&stage_cfg, lattice, policy)
        }
        Some(p) => {
            // The share of the previous parameters a stage starts from (1: all).
            let scaled: Vec<AnyPolicy> = p
                .iter()
                .map(|q| {
                    let mut q = q.clone();
                    if plan.sched.carry != 1.0 {
                        for v in q.as_dyn_mut().params_mut() {
                            *v *= plan.sched.carry;
                        }
                    }
                    q
                })
                .collect();
            let p = scaled.as_slice();
            let mut e = Engine::with_policy(&stage_cfg, lattice, carried(p, 0).clone());
            if cfg.learning != Learning::Pooled {
                let beta = cfg.beta.at(used, cfg.episodes);
                e.learners = (0..size as u32)
                    .map(|i| Learner::new(carried(p, i).clone(), cfg.alpha, beta))
                    .collect();
            }
            e
        }
    };
    engine.episode = used;
    if plan.sched.restart_temperature {
        engine.restart_schedule(used, plan.budget(k, used));
    }
    Ok(engine)
}

/// Runs IGAPS under `cfg` in-process, calling `each` after every episode (with all rows
/// so far).
pub fn run_igaps(
    cfg: &RunConfig,
    mut each: impl FnMut(&EpisodeResult, &[EpisodeResult]),
) -> Result<IgapsRun, IgapsError> {
    run_igaps_from(cfg, None, |_, rows| {
        if let Some(r) = rows.last() {
            each(r, rows);
        }
        true
    })
}

/// The state an IGAPS run resumes from: the rows so far and the engine of the stage the
/// checkpoint was taken in, with its learners' and generators' state (see
/// [`resume_engine`]).
pub struct Resume {
    pub rows: Vec<EpisodeResult>,
    pub engine: Engine,
}

/// Runs IGAPS under `cfg` in-process (from the start, or from `resume`), calling `each`
/// after every episode with the engine and all rows so far; `each` returning `false`
/// stops the run after that episode.
pub fn run_igaps_from(
    cfg: &RunConfig,
    resume: Option<Resume>,
    mut each: impl FnMut(&Engine, &[EpisodeResult]) -> bool,
) -> Result<IgapsRun, IgapsError> {
    let plan = StagePlan::of(cfg)?;
    let mut rows: Vec<EpisodeResult> = Vec::with_capacity(cfg.episodes as usize);
    let mut stages = Vec::with_capacity(plan.stages());
    let mut prev: Option<Engine> = None;
    let mut first_stage = 0;
    // The engine of the stage under way at the checkpoint, and the episode it began at.
    let mut resumed: Option<(Engine, usize)> = None;
    if let Some(r) = resume {
        let at = plan.resume_point(&r.rows)?;
        rows = r.rows;
        stages = at.done;
        first_stage = at.stage;
        if at.boundary {
            // The engine holds the finished stage's learners: the next stage starts
            // from their tables.
            prev = Some(r.engine);
        } else {
            resumed = Some((r.engine, at.start as usize));
        }
    }
    for k in first_stage..plan.stages() {
        let (mut engine, start) = match resumed.take() {
            Some(e) => e,
            None => {
                let policies: Option<Vec<AnyPolicy>> = prev
                    .as_ref()
                    .map(|p| p.learners.iter().map(|l| l.policy.clone()).collect());
                let used = rows.len() as u32;
                (
                    stage_engine(&plan, k, policies.as_deref(), used)?,
                    rows.len(),
                )
            }
        };
        let end = loop {
            if let Some(end) = plan.over(k, start as u32, &rows[start..]) {
                break end;
            }
            let r = engine.run_episode();
            rows.push(r);
            if !each(&engine, &rows) {
                return Ok(IgapsRun {
                    engine,
                    rows,
                    stages,
                    stopped: true,
                });
            }
        };
        let rec = plan.record(k, start as u32, &rows[start..], end);
        rec.log();
        stages.push(rec);
        prev = Some(engine);
    }
    // `prev` is the last stage's engine: sizes is non-empty (checked).
    let engine = prev.ok_or_else(|| IgapsError::BadSizes(plan.sched.sizes.clone()))?;
    Ok(IgapsRun {
        engine,
        rows,
        stages,
        stopped: false,
    })
}

/// The state an IGAPS run resumes with from checkpoint `ck` (read from `path`) and the
/// curve up to it, `rows`.
pub fn resume_engine(
    cfg: &RunConfig,
    ck: &Checkpoint,
    rows: &[EpisodeResult],
    path: &str,
) -> anyhow::Result<Resume> {
    let plan = StagePlan::of(cfg)?;
    let rows = rows.to_vec();
    let (k, start) = plan
        .resume_point(&rows)
        .map_err(|e| anyhow::anyhow!("{path}: {e}"))?
        .state_stage();
    ck.expect_run(&cfg.to_toml(), plan.size(k), path)?;
    let mut engine = stage_engine(&plan, k, None, start)?;
    crate::checkpoint::restore_engine(&mut engine, ck, path)?;
    Ok(Resume { rows, engine })
}

/// Prints one line per stage.
pub fn print_stages(stages: &[StageRecord]) {
    for s in stages {
        println!(
            "  stage {}: {} modules, episodes {}..{} ({}), final mean reward {:.3}",
            s.stage,
            s.modules,
            s.first_episode,
            s.first_episode + s.episodes,
            s.end.name(),
            s.final_mean
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::train::engine_checkpoint;
    use shared::config::Algorithm;

    fn cfg(modules: u32, episodes: u32, seed: u64, sched: Option<IgapsSchedule>) -> RunConfig {
        let mut c = RunConfig::default();
        c.algorithm = Algorithm::Igaps;
        c.robot.modules = Some(modules);
        c.episodes = episodes;
        c.seed = seed;
        c.igaps = sched;
        c
    }

    fn fixed(sizes: Vec<u32>, per_stage: u32) -> IgapsSchedule {
        IgapsSchedule {
            sizes,
            max_stage_episodes: per_stage,
            min_stage_episodes: per_stage,
            plateau_window: per_stage, // 2 * window > per stage: never a plateau
            plateau_tolerance: 0.05,
            carry: 1.0,
            restart_temperature: false,
            placement: Default::default(),
        }
    }

    #[test]
    fn episodes_are_counted_across_stages() {
        let c = cfg(6, 100, 3, Some(fixed(vec![2, 4, 6], 20)));
        let run = run_igaps(&c, |_, _| {}).expect("runs");
        assert_eq!(run.rows.len(), 100);
        assert!(run
            .rows
            .iter()
            .enumerate()
            .all(|(i, r)| r.episode == i as u32));
        let sizes: Vec<(u32, u32, u32)> = run
            .stages
            .iter()
            .map(|s| (s.modules, s.first_episode, s.episodes))
            .collect();
        assert_eq!(sizes, vec![(2, 0, 20), (4, 20, 20), (6, 40, 60)]);
        assert!(run.rows[..20].iter().all(|r| r.modules == 2));
        assert!(run.rows[40..].iter().all(|r| r.modules == 6));
        assert_eq!(run.stages[2].end, StageEnd::Final);
    }

    #[test]
    fn one_stage_igaps_is_gaps() {
        let c = cfg(6, 60, 9, Some(fixed(vec![6], 60)));
        let run = run_igaps(&c, |_, _| {}).expect("runs");
        let mut g = c.clone();
        g.algorithm = Algorithm::Gaps;
        g.igaps = None;
        let (_, rows) = crate::train::run_engine(&g, |_, _| {}).expect("runs");
        assert_eq!(run.rows, rows);
    }

    #[test]
    fn parameters_carry_over_between_stages() {
        let c = cfg(4, 80, 5, Some(fixed(vec![2, 4], 30)));
        let run = run_igaps(&c, |_, _| {}).expect("runs");
        // Replay by hand: 30 episodes on 2 modules from zero, then 50 on 4 modules from
        // that table, with the stage seeds and the global beta schedule.
        let mut s0 = c.clone();
        s0.seed = stage_seed(c.seed, 0);
        let mut e0 = Engine::with_policy(
            &s0,
            Lattice::rectangle(2),
            crate::engine::initial_policy(&s0)
                .map_err(EngineError::from)
                .expect("policy"),
        );
        for _ in 0..30 {
            e0.run_episode();
        }
        let carried = e0.policy_of(0).clone();
        assert!(
            carried.as_dyn().params().iter().any(|&v| v != 0.0),
            "stage 0 learned something"
        );
        let mut s1 = c.clone();
        s1.seed = stage_seed(c.seed, 1);
        let mut e1 = Engine::with_policy(&s1, Lattice::rectangle(4), carried);
        e1.episode = 30;
        let tail: Vec<EpisodeResult> = (0..50).map(|_| e1.run_episode()).collect();
        assert_eq!(&run.rows[30..], tail.as_slice());
        assert_eq!(
            run.engine.policy_of(0).as_dyn().params(),
            e1.policy_of(0).as_dyn().params()
        );
    }

    #[test]
    fn a_stage_starts_from_the_carried_share_of_the_table() {
        let mut sched = fixed(vec![2, 4], 30);
        sched.carry = 0.5;
        let c = cfg(4, 60, 5, Some(sched));
        let plan = StagePlan::of(&c).expect("plan");
        let mut e0 = stage_engine(&plan, 0, None, 0).expect("stage 0");
        for _ in 0..30 {
            e0.run_episode();
        }
        let learned = e0.policy_of(0).clone();
        let e1 = stage_engine(&plan, 1, Some(std::slice::from_ref(&learned)), 30).expect("1");
        let half: Vec<f64> = learned.as_dyn().params().iter().map(|v| v * 0.5).collect();
        assert!(half.iter().any(|&v| v != 0.0));
        assert_eq!(e1.policy_of(0).as_dyn().params(), half.as_slice());
        // carry 1 (the default) is today's rule: the table as it was.
        let plan1 = StagePlan::of(&cfg(4, 60, 5, Some(fixed(vec![2, 4], 30)))).expect("plan");
        let e1 = stage_engine(&plan1, 1, Some(std::slice::from_ref(&learned)), 30).expect("1");
        assert_eq!(e1.policy_of(0).as_dyn().params(), learned.as_dyn().params());
    }

    #[test]
    fn placements_take_the_targets_own_modules() {
        let c = cfg(6, 10, 1, None);
        let target = Lattice::rectangle(6); // 3 wide, 2 high
        let cells = |p: StagePlacement, k: u32| -> Vec<(i32, i32)> {
            let l = stage_lattice_placed(&c, &target, k, p);
            assert!(l.is_connected());
            let mut v: Vec<(i32, i32)> = l.positions().iter().map(|q| (q.x, q.y)).collect();
            v.sort();
            v
        };
        // Compact: the rectangle of the size (2 = a horizontal pair).
        assert_eq!(cells(StagePlacement::Compact, 2), vec![(0, 0), (1, 0)]);
        // Front: columns from the West (the first 2 are the west column; added at the East).
        assert_eq!(cells(StagePlacement::Front, 2), vec![(0, 0), (0, 1)]);
        assert_eq!(
            cells(StagePlacement::Front, 4),
            vec![(0, 0), (0, 1), (1, 0), (1, 1)]
        );
        // Back: the east columns (added at the West).
        assert_eq!(cells(StagePlacement::Back, 2), vec![(2, 0), (2, 1)]);
        // Top: row by row from the bottom (added on top).
        assert_eq!(
            cells(StagePlacement::Top, 4),
            vec![(0, 0), (0, 1), (1, 0), (2, 0)]
        );
        assert_eq!(cells(StagePlacement::Top, 6).len(), 6);
    }

    #[test]
    fn independent_learners_carry_their_own_tables() {
        let mut c = cfg(4, 40, 2, Some(fixed(vec![2, 4], 20)));
        c.learning = Learning::Independent;
        let run = run_igaps(&c, |_, _| {}).expect("runs");
        assert_eq!(run.engine.learners.len(), 4);
        assert_eq!(run.rows.len(), 40);
    }

    #[test]
    fn a_plateau_ends_a_stage_early() {
        let sched = IgapsSchedule {
            sizes: vec![2, 4],
            max_stage_episodes: 5000,
            min_stage_episodes: 50,
            plateau_window: 25,
            plateau_tolerance: 10.0, // anything short of a big jump counts as a plateau
            carry: 1.0,
            restart_temperature: false,
            placement: Default::default(),
        };
        let c = cfg(4, 400, 1, Some(sched));
        let run = run_igaps(&c, |_, _| {}).expect("runs");
        assert_eq!(run.stages[0].end, StageEnd::Plateau);
        assert_eq!(run.stages[0].episodes, 50);
        assert_eq!(run.stages[1].episodes, 350);
    }

    /// Stops a run after `at` episodes, checkpoints it, resumes from the checkpoint.
    fn stop_and_resume(c: &RunConfig, at: usize) -> Vec<EpisodeResult> {
        let mut ck = None;
        let first = run_igaps_from(c, None, |engine, rows| {
            if rows.len() == at {
                let text = crate::output::curve_csv(rows);
                let mark = crate::curve::CurveMark::of_text(&text, at as u32);
                ck = Some((engine_checkpoint(c, engine, mark), rows.to_vec()));
                return false;
            }
            true
        })
        .expect("runs");
        assert!(first.stopped);
        let (ck, rows) = ck.expect("checkpointed");
        let ck = Checkpoint::from_bytes(&ck.to_bytes().expect("encodes"), "ck").expect("decodes");
        let resume = resume_engine(c, &ck, &rows, "ck").expect("resumes");
        let rest = run_igaps_from(c, Some(resume), |_, _| true).expect("runs");
        assert!(!rest.stopped);
        rest.rows
    }

    #[test]
    fn a_resumed_run_equals_the_uninterrupted_one_mid_stage_and_at_boundaries() {
        for learning in [Learning::Pooled, Learning::Independent] {
            let mut c = cfg(6, 70, 4, Some(fixed(vec![2, 4, 6], 20)));
            c.learning = learning;
            let whole = run_igaps(&c, |_, _| {}).expect("runs");
            // 20 and 40 end stages; 33 is mid-stage; 1 in the first stage; 69 the last.
            for at in [1, 20, 33, 40, 69] {
                assert_eq!(stop_and_resume(&c, at), whole.rows, "{learning:?} at {at}");
            }
        }
        // Stages ended by a plateau.
        let sched = IgapsSchedule {
            sizes: vec![2, 4],
            max_stage_episodes: 5000,
            min_stage_episodes: 10,
            plateau_window: 5,
            plateau_tolerance: 10.0,
            carry: 1.0,
            restart_temperature: false,
            placement: Default::default(),
        };
        let c = cfg(4, 40, 1, Some(sched));
        let whole = run_igaps(&c, |_, _| {}).expect("runs");
        assert_eq!(whole.stages[0].end, StageEnd::Plateau);
        let boundary = whole.stages[0].episodes as usize;
        for at in [boundary - 1, boundary, boundary + 3] {
            assert_eq!(stop_and_resume(&c, at), whole.rows, "plateau run at {at}");
        }
    }

    #[test]
    fn the_position_of_a_curve_follows_the_plan() {
        let c = cfg(6, 70, 4, Some(fixed(vec![2, 4, 6], 20)));
        let whole = run_igaps(&c, |_, _| {}).expect("runs");
        let plan = StagePlan::of(&c).expect("plan");
        let p = plan.position(&whole.rows[..33]).expect("fits");
        assert_eq!(p.current, Some((1, 20)));
        assert_eq!(p.done, whole.stages[..1].to_vec());
        let p = plan.position(&whole.rows[..40]).expect("fits");
        assert_eq!(p.current, Some((2, 40)));
        let p = plan.position(&whole.rows).expect("fits");
        assert_eq!(p.current, None);
        assert_eq!(p.done, whole.stages);
        // A curve of another run (6 modules from the start) does not fit.
        let mut other = whole.rows.clone();
        other[5].modules = 6;
        assert!(plan.position(&other).is_err());
    }

    #[test]
    fn bad_schedules_are_refused() {
        let c = cfg(6, 50, 1, Some(fixed(vec![2, 4], 10)));
        assert!(matches!(
            run_igaps(&c, |_, _| {}),
            Err(IgapsError::LastStage { .. })
        ));
        let c = cfg(6, 50, 1, Some(fixed(vec![2, 8], 10)));
        assert!(matches!(
            run_igaps(&c, |_, _| {}),
            Err(IgapsError::StageTooLarge { .. })
        ));
    }

    #[test]
    fn stages_of_a_lattice_file_are_connected_parts_on_the_same_terrain() {
        let text = "....\n###.\n###.\nXXXX\n";
        let target = world::parse_lattice(text, "t").expect("parses");
        let mut c = cfg(6, 10, 1, None);
        c.robot = shared::config::RobotSpec {
            modules: None,
            lattice: Some(text.into()),
            lattice_file: None,
        };
        for size in 1..=6 {
            let l = stage_lattice(&c, &target, size);
            assert_eq!(l.module_count(), size as usize);
            assert!(l.is_connected());
            assert_eq!(l.obstacles(), target.obstacles());
        }
    }

    #[test]
    fn igaps_learns_on_four_modules() {
        let sched = IgapsSchedule {
            sizes: vec![2, 4],
            max_stage_episodes: 400,
            min_stage_episodes: 200,
            plateau_window: 100,
            plateau_tolerance: 0.05,
            carry: 1.0,
            restart_temperature: false,
            placement: Default::default(),
        };
        let c = cfg(4, 1500, 4, Some(sched));
        let run = run_igaps(&c, |_, _| {}).expect("runs");
        // The untrained policy on 4 modules (alpha = 0: theta stays 0).
        let mut random = c.clone();
        random.algorithm = Algorithm::Gaps;
        random.igaps = None;
        random.alpha = 0.0;
        random.episodes = 200;
        let (_, r0) = crate::train::run_engine(&random, |_, _| {}).expect("runs");
        let before = mean_reward(&r0);
        let last = mean_reward(&run.rows[run.rows.len() - 100..]);
        assert!(last > before + 3.0, "untrained {before}, last {last}");
        assert!(run.rows[run.rows.len() - 100..]
            .iter()
            .all(|r| r.modules == 4));
    }
}
