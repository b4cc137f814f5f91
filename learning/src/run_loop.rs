//! The one run loop of `coordinator train` (GAPS, LLGAPS, IGAPS) and `coordinator swarm`:
//! episodes until the end, IGAPS stage after stage, a progress bar, a checkpoint every K
//! episodes and at a clean stop (Ctrl-C, SIGTERM, `--stop-after`), and the files a run
//! writes. What runs an episode is an [`Episodes`]: the in-process engine
//! ([`crate::train`]) or the swarm's driver (`coordinator::swarm`).

use crate::checkpoint::{self, Checkpoint};
use crate::checkpoint_writer::Writer;
use crate::curve::{self, CurveLog, CurveMark};
use crate::engine::EpisodeResult;
use crate::igaps::{StagePlan, StageRecord};
use crate::output::{mean_reward, RunDir};
use anyhow::{bail, Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use shared::config::RunConfig;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Instant;

/// What runs a run's episodes.
pub trait Episodes {
    /// Runs episode `e` at temperature `beta` (and the learners' update): its row, and
    /// what happened to the run in it (the `event` column; empty when nothing did).
    fn episode(&mut self, e: u32, beta: f64) -> Result<(EpisodeResult, String)>;
    /// IGAPS: stage `k` of `plan` begins now, after `used` episodes, from the learners
    /// the stage before ended with.
    fn enter_stage(&mut self, plan: &StagePlan, k: usize, used: u32, beta: f64) -> Result<()>;
    /// Whether the user asked the run to stop (Ctrl-C, SIGTERM).
    fn interrupted(&mut self) -> bool;
    /// The run's state after the episodes of the curve at `curve`; `None` if none can be
    /// taken now (the last one stands).
    fn checkpoint(&mut self, curve: CurveMark) -> Result<Option<Checkpoint>>;
    /// Writes the learned policies (`policy.bin`, `policies/`) at the run's end.
    fn save_policies(&mut self, dir: &RunDir, rows: &[EpisodeResult]) -> Result<()>;
    /// The run failed with `err` (in an episode or a checkpoint). If what failed can be
    /// replaced (the swarm: its world-server died, within its restart budget), replaces
    /// it, rolls every node back to the last checkpoint this run took, cuts `p` back to
    /// it (`plan`: its IGAPS stage too), and returns the checkpoint's curve mark: the run
    /// goes on from there. `None`: the run stops with `err`.
    fn recover(
        &mut self,
        _err: &anyhow::Error,
        _plan: Option<&StagePlan>,
        _p: &mut Progress,
    ) -> Result<Option<CurveMark>> {
        Ok(None)
    }
}

/// A run to continue: its checkpoint and the curve up to it, read from `curve.csv` and
/// checked against the checkpoint's mark (an old checkpoint holds its curve itself).
pub struct Resumed {
    pub ck: Checkpoint,
    pub rows: Vec<EpisodeResult>,
    /// The checkpoint file's name, for errors.
    pub name: String,
    /// The events of an old checkpoint's curve, which `curve.csv` is written anew from.
    old_events: Option<Vec<String>>,
}

impl Resumed {
    /// Reads `dir`'s checkpoint and its curve; writes nothing.
    pub fn load(dir: &RunDir) -> Result<Resumed> {
        let path = dir.path(checkpoint::FILE_NAME);
        let name = path.display().to_string();
        let (ck, old) = Checkpoint::load_with_curve(&path)?;
        let (rows, old_events) = match old {
            Some(curve) => {
                let (rows, events) = checkpoint::unzip_rows(&curve);
                (rows, Some(events))
            }
            None => {
                let (rows, _) = curve::check(&dir.path(curve::FILE_NAME), &ck.curve)
                    .with_context(|| format!("resuming from {name}"))?;
                (rows, None)
            }
        };
        Ok(Resumed {
            ck,
            rows,
            name,
            old_events,
        })
    }

    /// `curve.csv` open to append after the checkpoint's rows: cut back to them (or
    /// written anew from an old checkpoint's curve).
    pub fn open_curve(&self, dir: &RunDir) -> Result<CurveLog> {
        let path = dir.path(curve::FILE_NAME);
        Ok(match &self.old_events {
            Some(events) => CurveLog::rewrite(&path, &self.rows, events)?,
            None => CurveLog::open_at(&path, &self.ck.curve)?,
        })
    }
}

/// `curve.csv` of a run that starts or goes on: new, or after `resumed`'s checkpoint.
pub fn open_curve(dir: &RunDir, resumed: Option<&Resumed>) -> Result<CurveLog> {
    match resumed {
        Some(r) => r.open_curve(dir),
        None => Ok(CurveLog::create(&dir.path(curve::FILE_NAME))?),
    }
}

/// Where a run stands: its rows so far and, for IGAPS, its stages.
#[derive(Clone, Debug, Default)]
pub struct Progress {
    pub rows: Vec<EpisodeResult>,
    /// IGAPS: the stages finished, the stage under way and the episode it began at.
    pub stages: Vec<StageRecord>,
    pub stage: usize,
    pub stage_start: usize,
}

impl Progress {
    /// Where a run whose curve so far is `rows` (a checkpoint's; none for a fresh run)
    /// stands under `plan`; with IGAPS, whether the checkpoint was taken at a stage's end
    /// (`true`: the checkpoint holds the finished stage's state and stage
    /// [`Progress::stage`] begins now from it).
    pub fn of(plan: Option<&StagePlan>, rows: Vec<EpisodeResult>) -> Result<(Progress, bool)> {
        let mut p = Progress {
            rows,
            ..Progress::default()
        };
        let mut boundary = false;
        if let Some(plan) = plan {
            let at = plan
                .resume_point(&p.rows)
                .map_err(|e| anyhow::anyhow!("the checkpoint's curve: {e}"))?;
            boundary = at.boundary;
            (p.stage, p.stage_start) = (at.stage, at.start as usize);
            p.stages = at.done;
        }
        Ok((p, boundary))
    }

    /// IGAPS: whether the stage under way is over after the rows so far; if so, records
    /// it and says whether it was the last (`Some(true)`).
    pub fn close_stage(&mut self, plan: &StagePlan) -> Option<bool> {
        let stage_rows = &self.rows[self.stage_start..];
        let end = plan.over(self.stage, self.stage_start as u32, stage_rows)?;
        let rec = plan.record(self.stage, self.stage_start as u32, stage_rows, end);
        rec.log();
        self.stages.push(rec);
        Some(plan.is_last(self.stage))
    }

    /// IGAPS: the next stage begins now.
    pub fn next_stage(&mut self) {
        self.stage += 1;
        self.stage_start = self.rows.len();
    }

    pub fn done(&self) -> u32 {
        self.rows.len() as u32
    }
}

/// Checkpoint options of a run (`--checkpoint-every`, `--resume`, `--stop-after`).
#[derive(Clone, Debug)]
pub struct CheckpointOptions {
    /// Write a checkpoint every this many episodes (0: only at the end or a clean stop).
    pub every: u32,
    /// Continue the run whose directory holds this checkpoint.
    pub resume: bool,
    /// Stop cleanly after this many episodes (as on Ctrl-C, with a checkpoint, but a
    /// success): a long run in chunks.
    pub stop_after: Option<u32>,
    /// The shortest time between two checkpoints written to disk
    /// ([`crate::checkpoint_writer`]).
    pub min_interval: std::time::Duration,
}

impl CheckpointOptions {
    /// Whether a run that has done `done` of `total` episodes stops here as asked.
    pub fn stops_at(&self, done: u32, total: u32) -> bool {
        self.stop_after == Some(done) && done < total
    }
}

impl Default for CheckpointOptions {
    fn default() -> Self {
        CheckpointOptions {
            every: 100,
            resume: false,
            stop_after: None,
            min_interval: crate::checkpoint_writer::MIN_INTERVAL,
        }
    }
}

/// What a finished run reports.
pub struct Summary {
    pub episodes: usize,
    pub first: f64,
    pub last: f64,
    pub best_smoothed: f64,
    pub seconds: f64,
    /// The run stopped as asked (`--stop-after`) before its last episode.
    pub stopped_at: Option<u32>,
}

impl Summary {
    pub fn of(rows: &[EpisodeResult], seconds: f64) -> Summary {
        let w = 100.min(rows.len()).max(1);
        let mut best = f64::NEG_INFINITY;
        let mut acc = 0.0;
        for (i, r) in rows.iter().enumerate() {
            acc += r.reward;
            if i >= w {
                acc -= rows[i - w].reward;
            }
            if i + 1 >= w {
                best = best.max(acc / w as f64);
            }
        }
        Summary {
            episodes: rows.len(),
            first: mean_reward(&rows[..w.min(rows.len())]),
            last: smoothed(rows, w),
            best_smoothed: best,
            seconds,
            stopped_at: None,
        }
    }

    pub fn print(&self, what: &str) {
        let w = 100.min(self.episodes);
        println!(
            "{what}: {} episodes in {:.2} s ({:.0} episodes/s)\n  mean reward, first {w}: {:.3}   last {w}: {:.3}   best {w}-episode mean: {:.3}",
            self.episodes,
            self.seconds,
            self.episodes as f64 / self.seconds.max(1e-9),
            self.first,
            self.last,
            self.best_smoothed
        );
        if let Some(k) = self.stopped_at {
            println!("  stopped after episode {k} as asked (--stop-after): checkpoint written, continue with --resume");
        }
    }

    /// This summary, of a run stopped after `episodes` episodes as asked.
    pub fn stopped(mut self, episodes: u32) -> Summary {
        self.stopped_at = Some(episodes);
        self
    }
}

/// A progress bar over `len` episodes that shows the smoothed reward.
pub fn progress_bar(len: u64, label: &str) -> ProgressBar {
    let pb = ProgressBar::new(len);
    pb.set_style(
        ProgressStyle::with_template(
            "{prefix} [{elapsed_precise}] {bar:40.cyan/blue} {pos}/{len} ep  {msg}",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    pb.set_prefix(label.to_string());
    pb
}

/// Smoothed reward: the mean of the last `window` episodes.
pub fn smoothed(rows: &[EpisodeResult], window: usize) -> f64 {
    mean_reward(&rows[rows.len().saturating_sub(window)..])
}

/// Set when the user asks the run to stop (SIGINT / SIGTERM): the run then checkpoints
/// and exits cleanly.
pub fn stop_flag() -> Arc<AtomicBool> {
    let flag = Arc::new(AtomicBool::new(false));
    let f = flag.clone();
    let spawned = std::thread::Builder::new()
        .name("signals".into())
        .spawn(move || {
            let Ok(rt) = tokio::runtime::Builder::new_current_thread()
                .enable_all()
                .build()
            else {
                return;
            };
            rt.block_on(async move {
                let Ok(mut term) =
                    tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())
                else {
                    return;
                };
                tokio::select! {
                    _ = tokio::signal::ctrl_c() => {}
                    _ = term.recv() => {}
                }
                f.store(true, Ordering::SeqCst);
            });
        });
    if let Err(e) = spawned {
        tracing::warn!(error = %e, "cannot watch for Ctrl-C; no checkpoint on interrupt");
    }
    flag
}

/// How the loop ended.
enum End {
    Finished,
    /// Stopped as asked (`--stop-after`).
    Stopped,
    /// Stopped by the user (Ctrl-C).
    Interrupted,
}

/// Takes the run's checkpoints, once per episode count, and hands them to the writer
/// ([`crate::checkpoint_writer`]), which writes them durably while the run goes on.
struct Saver {
    writer: Writer,
    /// The episodes done at the last checkpoint taken: a resumed run's is the one it
    /// resumed from (taken again right at the resume point, after an IGAPS stage's
    /// set-up, it would hold the new stage's state where a resume expects the finished
    /// stage's).
    at: Option<u32>,
}

impl Saver {
    /// A checkpoint after the episodes so far (`p`), which marks the curve's rows (handed
    /// to the kernel first; the writer syncs them before the checkpoint).
    fn save<E: Episodes>(&mut self, run: &mut E, p: &Progress, curve: &mut CurveLog) -> Result<()> {
        if self.at == Some(p.done()) {
            return Ok(());
        }
        debug_assert_eq!(curve.rows(), p.done());
        curve.flush()?;
        let mark = curve.position();
        let taken = run
            .checkpoint(mark)
            .with_context(|| format!("checkpoint after episode {}", p.done()))?;
        if let Some(c) = taken {
            let bytes = c.to_bytes().context("encoding the checkpoint")?;
            self.writer
                .submit(bytes, p.done())
                .context("writing the checkpoint")?;
            self.at = Some(p.done());
        }
        Ok(())
    }

    /// Waits until the last checkpoint taken is on disk.
    fn wait(&self) -> Result<Option<u32>> {
        self.writer.wait().context("writing the checkpoint")
    }
}

/// Runs `cfg` from where `p` stands to its end (or a clean stop) with `run`, writing
/// `dir`'s files: `curve.csv` (`curve`: a row appended as each episode ends, also when
/// the run stops early or fails), `timings.csv`, `stages.csv` (IGAPS), `checkpoint.bin`
/// (every `ck.every` episodes, at an IGAPS stage's end, at a stop and at the end) and the
/// policies (at the end). A failure the run can recover from ([`Episodes::recover`])
/// rolls the run back to its last checkpoint and it goes on from there.
#[allow(clippy::too_many_arguments)]
pub fn run_loop<E: Episodes>(
    run: &mut E,
    cfg: &RunConfig,
    plan: Option<&StagePlan>,
    dir: &RunDir,
    ck: &CheckpointOptions,
    label: &str,
    p: &mut Progress,
    mut curve: CurveLog,
) -> Result<Summary> {
    let mut saver = Saver {
        writer: Writer::new(
            dir.path(checkpoint::FILE_NAME),
            curve.sync_handle()?,
            ck.resume.then(|| p.done()),
            ck.min_interval,
        )?,
        at: ck.resume.then(|| p.done()),
    };
    let pb = progress_bar(u64::from(cfg.episodes), label);
    pb.set_position(p.rows.len() as u64);
    let t0 = Instant::now();
    let end: Result<End> = (|| loop {
        let done = p.done();
        let beta = cfg.beta.at(done, cfg.episodes);
        let stop = |run: &mut E| -> Option<End> {
            if ck.stops_at(done, cfg.episodes) {
                Some(End::Stopped)
            } else if run.interrupted() {
                Some(End::Interrupted)
            } else {
                None
            }
        };
        match plan {
            Some(stages) => match p.close_stage(stages) {
                Some(true) => return Ok(End::Finished),
                // A checkpoint at the stage's end holds the finished stage's state: a
                // run resumed from it (or rolled back to it) begins the next stage from
                // it. A run that stops here keeps it too.
                Some(false) if stop(run).is_none() => {
                    let saved = saver.save(run, p, &mut curve);
                    if let Err(e) = saved {
                        recover(run, e, plan, p, &mut curve, &mut saver, &pb)?;
                        continue;
                    }
                    p.next_stage();
                    run.enter_stage(stages, p.stage, done, beta)?;
                    continue;
                }
                _ => {}
            },
            None if done >= cfg.episodes => return Ok(End::Finished),
            None => {}
        }
        if let Some(end) = stop(run) {
            saver.save(run, p, &mut curve)?;
            return Ok(end);
        }
        let (r, event) = match run.episode(done, beta) {
            Ok(x) => x,
            Err(e) => {
                recover(run, e, plan, p, &mut curve, &mut saver, &pb)?;
                continue;
            }
        };
        p.rows.push(r);
        curve.append(&r, &event)?;
        pb.inc(1);
        if done % 16 == 0 || done + 1 == cfg.episodes {
            pb.set_message(format!(
                "{} modules, reward (mean of last 100) {:.2}",
                r.modules,
                smoothed(&p.rows, 100)
            ));
        }
        let done = done + 1;
        if ck.every > 0 && done % ck.every == 0 && done < cfg.episodes {
            if let Err(e) = saver.save(run, p, &mut curve) {
                recover(run, e, plan, p, &mut curve, &mut saver, &pb)?;
            }
        }
    })();
    pb.finish_and_clear();
    let seconds = t0.elapsed().as_secs_f64();
    // The curve so far is kept whatever happened.
    curve.flush()?;
    dir.write(
        "timings.csv",
        crate::output::timings_csv(seconds, p.rows.len()).as_bytes(),
    )?;
    if plan.is_some() {
        dir.write("stages.csv", crate::igaps::stages_csv(&p.stages).as_bytes())?;
    }
    // Every checkpoint taken on disk before the run reports how it ended.
    let landed = saver.wait();
    let end = end.map_err(|e| {
        let (done, at) = (p.done(), dir.dir.display());
        e.context(match landed.as_ref().ok().copied().flatten() {
            Some(k) => format!(
                "the run stopped after {done} episodes; its last checkpoint holds the first {k}: continue with --resume {at}"
            ),
            None => format!(
                "the run stopped after {done} episodes, before its first checkpoint: --resume {at} starts it again"
            ),
        })
    })?;
    landed?;
    match end {
        End::Stopped => Ok(Summary::of(&p.rows, seconds).stopped(p.done())),
        End::Interrupted => bail!(
            "interrupted after {} episodes; checkpoint written, continue with --resume {}",
            p.rows.len(),
            dir.dir.display()
        ),
        End::Finished => {
            curve.flush()?;
            let mark = curve.position();
            if let Some(c) = run.checkpoint(mark).context("the final checkpoint")? {
                let bytes = c.to_bytes().context("encoding the final checkpoint")?;
                saver.writer.submit(bytes, p.done())?;
                saver.wait().context("the final checkpoint")?;
            }
            run.save_policies(dir, &p.rows)?;
            if plan.is_some() {
                crate::igaps::print_stages(&p.stages);
            }
            Ok(Summary::of(&p.rows, seconds))
        }
    }
}

/// After `err`: the run rolled back to its last checkpoint if `run` recovers (its
/// curve cut back to the checkpoint's rows, no checkpoint written again at them), else
/// `err`.
fn recover<E: Episodes>(
    run: &mut E,
    err: anyhow::Error,
    plan: Option<&StagePlan>,
    p: &mut Progress,
    curve: &mut CurveLog,
    saver: &mut Saver,
    pb: &ProgressBar,
) -> Result<()> {
    // What was handed to the writer lands before the curve is cut back.
    saver.wait()?;
    let Some(mark) = run.recover(&err, plan, p)? else {
        return Err(err);
    };
    curve.rewind(&mark)?;
    saver.at = Some(p.done());
    pb.set_position(p.rows.len() as u64);
    Ok(())
}
