//! `coordinator train`: a learning run with the in-process engine.

use crate::engine::{Engine, EpisodeResult};
use crate::output::{curve_csv, mean_reward, RunDir};
use anyhow::Result;
use indicatif::{ProgressBar, ProgressStyle};
use shared::config::{Learning, RunConfig};
use std::time::Instant;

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

/// What a finished run reports.
pub struct Summary {
    pub episodes: usize,
    pub first: f64,
    pub last: f64,
    pub best_smoothed: f64,
    pub seconds: f64,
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
    }
}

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

/// Writes the outputs of a finished run.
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
        format!(
            "what,seconds\ntotal,{seconds:.6}\nper_episode,{:.9}\n",
            seconds / rows.len().max(1) as f64
        )
        .as_bytes(),
    )?;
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
    if cfg.learning == Learning::Independent {
        for id in 0..engine.modules() {
            dir.write(
                &format!("policies/module-{id}.bin"),
                &engine.policy_of(id).to_file(beta, &note).to_bytes(),
            )?;
        }
    }
    Ok(())
}

/// `coordinator train`.
pub fn train(cfg: &RunConfig, dir: &RunDir) -> Result<Summary> {
    if cfg.algorithm == shared::config::Algorithm::Igaps {
        return crate::igaps::train_igaps(cfg, dir);
    }
    let pb = progress_bar(u64::from(cfg.episodes), cfg.algorithm.name());
    let t0 = Instant::now();
    let (engine, rows) = run_engine(cfg, |r, rows| {
        pb.inc(1);
        if r.episode % 16 == 0 || r.episode + 1 == cfg.episodes {
            pb.set_message(format!(
                "reward (mean of last 100) {:.2}",
                smoothed(rows, 100)
            ));
        }
    })?;
    pb.finish_and_clear();
    let seconds = t0.elapsed().as_secs_f64();
    write_outputs(dir, cfg, &engine, &rows, seconds)?;
    Ok(Summary::of(&rows, seconds))
}
