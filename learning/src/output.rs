//! What a run writes into its directory: `curve.csv`, `timings.csv`, `run.toml`,
//! `policy.bin` (and `policies/` for independent learners).

use crate::engine::EpisodeResult;
use anyhow::{Context, Result};
use shared::policy_file::write_atomic;
use std::path::{Path, PathBuf};

/// The file in a swarm's run directory that names its iceoryx2 namespace (`coordinator
/// watch` reads it).
pub const RUN_ID_FILE: &str = "run-id";

/// The files of a run directory.
pub struct RunDir {
    pub dir: PathBuf,
}

impl RunDir {
    pub fn create(dir: &Path) -> Result<RunDir> {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("creating output directory {}", dir.display()))?;
        Ok(RunDir {
            dir: dir.to_path_buf(),
        })
    }

    pub fn path(&self, name: &str) -> PathBuf {
        self.dir.join(name)
    }

    /// Writes a file atomically.
    pub fn write(&self, name: &str, bytes: &[u8]) -> Result<()> {
        let p = self.path(name);
        if let Some(parent) = p.parent() {
            std::fs::create_dir_all(parent)
                .with_context(|| format!("creating {}", parent.display()))?;
        }
        write_atomic(&p, bytes).with_context(|| format!("writing {}", p.display()))
    }
}

/// `curve.csv`'s header: the engine's columns, then `event` (what went wrong in the
/// episode, e.g. `agent-3-died:inert`; empty when nothing did).
pub const CURVE_HEADER: &str = "episode,modules,reward,moves,failed,event";

/// `curve.csv`'s text: a header, then one row per episode (no events).
pub fn curve_csv(rows: &[EpisodeResult]) -> String {
    curve_csv_events(rows, &[])
}

/// `curve.csv`'s text with the `event` column of each row (`events[i]` for row `i`;
/// missing ones are empty).
pub fn curve_csv_events(rows: &[EpisodeResult], events: &[String]) -> String {
    let mut s = String::with_capacity(rows.len() * 24 + 64);
    s.push_str(CURVE_HEADER);
    s.push('\n');
    for (i, r) in rows.iter().enumerate() {
        push_curve_line(&mut s, r, events.get(i).map_or("", String::as_str));
    }
    s
}

/// Appends row `r` of `curve.csv` with its `event` (and the line's end) to `s`.
pub fn push_curve_line(s: &mut String, r: &EpisodeResult, event: &str) {
    s.push_str(&r.csv_row());
    s.push(',');
    // Events are our own words; keep the CSV plain whatever they say.
    s.extend(
        event
            .chars()
            .filter(|c| !matches!(c, ',' | '"' | '\n' | '\r')),
    );
    s.push('\n');
}

/// Parses a `curve.csv` back (for experiments, plots and resumed runs).
pub fn read_curve(path: &Path) -> Result<Vec<EpisodeResult>> {
    Ok(read_curve_events(path)?.0)
}

/// Parses a `curve.csv` back with its `event` column (empty where absent: curves written
/// before the column existed read too).
pub fn read_curve_events(path: &Path) -> Result<(Vec<EpisodeResult>, Vec<String>)> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    parse_curve(&bytes, &path.display().to_string())
}

/// Parses the text of a `curve.csv` (`name` names it in errors) with its `event` column.
pub fn parse_curve(bytes: &[u8], name: &str) -> Result<(Vec<EpisodeResult>, Vec<String>)> {
    let mut rdr = csv::ReaderBuilder::new().flexible(true).from_reader(bytes);
    let mut out = Vec::new();
    let mut events = Vec::new();
    for (i, rec) in rdr.records().enumerate() {
        let rec = rec.with_context(|| format!("{name}: line {}", i + 2))?;
        let field = |k: usize, what: &str| -> Result<&str> {
            rec.get(k)
                .with_context(|| format!("{name}: line {}: missing column {what}", i + 2))
        };
        let parse_err = |what: &str| format!("{name}: line {}: bad {what}", i + 2);
        out.push(EpisodeResult {
            episode: field(0, "episode")?
                .parse()
                .with_context(|| parse_err("episode"))?,
            modules: field(1, "modules")?
                .parse()
                .with_context(|| parse_err("modules"))?,
            reward: field(2, "reward")?
                .parse()
                .with_context(|| parse_err("reward"))?,
            moves: field(3, "moves")?
                .parse()
                .with_context(|| parse_err("moves"))?,
            failed: field(4, "failed")?
                .parse()
                .with_context(|| parse_err("failed"))?,
        });
        events.push(rec.get(5).unwrap_or("").to_string());
    }
    Ok((out, events))
}

/// Mean of the rewards of `rows`.
pub fn mean_reward(rows: &[EpisodeResult]) -> f64 {
    if rows.is_empty() {
        return 0.0;
    }
    rows.iter().map(|r| r.reward).sum::<f64>() / rows.len() as f64
}
