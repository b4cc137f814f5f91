//! IGAPS: incremental GAPS, stage by stage from a small robot up to the target size.
//!
//! # Stage rule (also docs/MODEL.md, "IGAPS stages")
//!
//! The schedule is `cfg.igaps` ([`IgapsSchedule`]); without one, the defaults of
//! `coordinator::args` (stages of 2, 4, 6, ... modules up to the target).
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
//!   the run's global episode number (not restarted per stage).
//! - **Randomness.** Stage 0 uses the run's seed (so a one-stage IGAPS run is exactly the
//!   GAPS run with that seed); stage k > 0 uses the seed drawn from
//!   `shared::rng::stream(seed, Stream::Aux(STAGE_STREAM + k))`.

use crate::engine::{Engine, EngineError, EpisodeResult};
use crate::output::{mean_reward, RunDir};
use crate::train::{progress_bar, smoothed, write_outputs, Summary};
use agent::Learner;
use anyhow::Context;
use shared::config::{IgapsSchedule, Learning, RunConfig};
use shared::rng::{self, RngCore, Stream};
use std::collections::VecDeque;
use std::time::Instant;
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

/// `stages.csv`'s text.
pub fn stages_csv(stages: &[StageRecord]) -> String {
    let mut s = String::from("stage,modules,first_episode,episodes,end,final_mean\n");
    for r in stages {
        s.push_str(&format!(
            "{},{},{},{},{},{}\n",
            r.stage,
            r.modules,
            r.first_episode,
            r.episodes,
            r.end.name(),
            r.final_mean
        ));
    }
    s
}

/// The schedule in force for `cfg`: its own, or the defaults for its robot.
pub fn schedule_of(cfg: &RunConfig, target: u32) -> IgapsSchedule {
    cfg.igaps.clone().unwrap_or_else(|| {
        crate::args::default_igaps(cfg.episodes, crate::args::default_stage_sizes(target))
    })
}

/// The robot of a stage of `size` modules (see the module doc).
pub fn stage_lattice(cfg: &RunConfig, target: &Lattice, size: u32) -> Lattice {
    if cfg.robot.lattice.is_none() {
        return Lattice::rectangle(size);
    }
    let n = target.module_count();
    let size = (size as usize).min(n);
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

/// A finished IGAPS run.
pub struct IgapsRun {
    /// The last stage's engine (its learners hold the final policy).
    pub engine: Engine,
    /// Every episode of every stage, numbered across stages.
    pub rows: Vec<EpisodeResult>,
    pub stages: Vec<StageRecord>,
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

/// Runs IGAPS under `cfg` in-process, calling `each` after every episode (with all rows
/// so far).
pub fn run_igaps(
    cfg: &RunConfig,
    mut each: impl FnMut(&EpisodeResult, &[EpisodeResult]),
) -> Result<IgapsRun, IgapsError> {
    // The target robot, as the engine builds it from the configuration.
    let target = Engine::new(cfg)?.lattice.clone();
    let n_target = target.module_count() as u32;
    let sched = schedule_of(cfg, n_target);
    check_sizes(&sched.sizes, n_target)?;
    let total = cfg.episodes;
    let k_stages = sched.sizes.len();
    let mut rows: Vec<EpisodeResult> = Vec::with_capacity(total as usize);
    let mut stages = Vec::with_capacity(k_stages);
    let mut prev: Option<Engine> = None;
    for (k, &size) in sched.sizes.iter().enumerate() {
        let last_stage = k + 1 == k_stages;
        let used = rows.len() as u32;
        let remaining = total - used;
        let budget = if last_stage {
            remaining
        } else {
            sched
                .max_stage_episodes
                .min(remaining.saturating_sub((k_stages - 1 - k) as u32))
        };
        let mut stage_cfg = cfg.clone();
        stage_cfg.seed = stage_seed(cfg.seed, k);
        let lattice = stage_lattice(cfg, &target, size);
        let mut engine = match &prev {
            None => {
                let policy =
                    crate::engine::initial_policy(&stage_cfg).map_err(EngineError::from)?;
                Engine::with_policy(&stage_cfg, lattice, policy)
            }
            Some(p) => {
                let mut e = Engine::with_policy(&stage_cfg, lattice, p.policy_of(0).clone());
                if cfg.learning == Learning::Independent {
                    let beta = cfg.beta.at(used, total);
                    let k_prev = p.learners.len().max(1);
                    e.learners = (0..size as usize)
                        .map(|i| {
                            Learner::new(p.learners[i % k_prev].policy.clone(), cfg.alpha, beta)
                        })
                        .collect();
                }
                e
            }
        };
        engine.episode = used;
        let start = rows.len();
        let mut end = if last_stage {
            StageEnd::Final
        } else {
            StageEnd::MaxEpisodes
        };
        for _ in 0..budget {
            let r = engine.run_episode();
            rows.push(r);
            each(&r, &rows);
            if !last_stage && plateau(&rows[start..], &sched) {
                end = StageEnd::Plateau;
                break;
            }
        }
        let w = sched.plateau_window.max(1) as usize;
        let stage_rows = &rows[start..];
        let rec = StageRecord {
            stage: k,
            modules: size,
            first_episode: used,
            episodes: stage_rows.len() as u32,
            end,
            final_mean: mean_reward(&stage_rows[stage_rows.len().saturating_sub(w)..]),
        };
        tracing::info!(
            stage = k,
            modules = size,
            first_episode = used,
            episodes = rec.episodes,
            end = end.name(),
            final_mean = rec.final_mean,
            "IGAPS stage done"
        );
        stages.push(rec);
        prev = Some(engine);
    }
    // `prev` is the last stage's engine: sizes is non-empty (checked).
    let engine = prev.ok_or_else(|| IgapsError::BadSizes(sched.sizes.clone()))?;
    Ok(IgapsRun {
        engine,
        rows,
        stages,
    })
}

/// `coordinator train --algorithm igaps`: runs IGAPS and writes the run's files
/// (`curve.csv` with episodes numbered across stages, `stages.csv`, `policy.bin`,
/// `run.toml`, `timings.csv`).
pub fn train_igaps(cfg: &RunConfig, dir: &RunDir) -> anyhow::Result<Summary> {
    let pb = progress_bar(u64::from(cfg.episodes), cfg.algorithm.name());
    let t0 = Instant::now();
    let run = run_igaps(cfg, |r, rows| {
        pb.inc(1);
        if r.episode % 16 == 0 || r.episode + 1 == cfg.episodes {
            pb.set_message(format!(
                "{} modules, reward (mean of last 100) {:.2}",
                r.modules,
                smoothed(rows, 100)
            ));
        }
    })
    .context("running IGAPS")?;
    pb.finish_and_clear();
    let seconds = t0.elapsed().as_secs_f64();
    write_outputs(dir, cfg, &run.engine, &run.rows, seconds)?;
    dir.write("stages.csv", stages_csv(&run.stages).as_bytes())?;
    for s in &run.stages {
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
    Ok(Summary::of(&run.rows, seconds))
}

#[cfg(test)]
mod tests {
    use super::*;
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
        };
        let c = cfg(4, 400, 1, Some(sched));
        let run = run_igaps(&c, |_, _| {}).expect("runs");
        assert_eq!(run.stages[0].end, StageEnd::Plateau);
        assert_eq!(run.stages[0].episodes, 50);
        assert_eq!(run.stages[1].episodes, 350);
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
