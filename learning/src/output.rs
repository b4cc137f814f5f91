//! What a run writes into its directory: `curve.csv`, `timings.csv`, `run.toml`,
//! `policy.bin` (and `policies/` for independent learners).

use crate::engine::EpisodeResult;
use crate::table::{self, Shortest};
use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};
use shared::policy_file::write_atomic;
use std::borrow::Cow;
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
/// episode, e.g. `agent-3-died:inert`; empty when nothing did): the fields of
/// [`CurveLine`].
pub const CURVE_HEADER: &str = "episode,modules,reward,moves,failed,event";

/// One row of `curve.csv` as it is written (the reward as `{}` prints it).
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct CurveLine<'a> {
    pub episode: u32,
    pub modules: u32,
    pub reward: Shortest,
    pub moves: u64,
    pub failed: u64,
    pub event: &'a str,
}

/// One row of `curve.csv` as it is read (`event` empty where absent: curves written
/// before the column existed read too), and as checkpoints of format versions 1 and 2
/// saved it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CurveRow {
    pub episode: u32,
    pub modules: u32,
    pub reward: f64,
    pub moves: u64,
    pub failed: u64,
    /// The `event` column (empty when nothing happened).
    #[serde(default)]
    pub event: String,
}

/// The episodes of `rows`, and their events beside them.
pub fn unzip_curve(rows: impl IntoIterator<Item = CurveRow>) -> (Vec<EpisodeResult>, Vec<String>) {
    rows.into_iter()
        .map(|r| {
            (
                EpisodeResult {
                    episode: r.episode,
                    modules: r.modules,
                    reward: r.reward,
                    moves: r.moves,
                    failed: r.failed,
                },
                r.event,
            )
        })
        .unzip()
}

impl EpisodeResult {
    /// Episode `self`'s row of `curve.csv`, with `event`.
    pub fn curve_line<'a>(&self, event: &'a str) -> CurveLine<'a> {
        CurveLine {
            episode: self.episode,
            modules: self.modules,
            reward: Shortest(self.reward),
            moves: self.moves,
            failed: self.failed,
            event,
        }
    }
}

/// `curve.csv`'s text: a header, then one row per episode (no events).
pub fn curve_csv(rows: &[EpisodeResult]) -> String {
    curve_csv_events(rows, &[])
}

/// `curve.csv`'s text with the `event` column of each row (`events[i]` for row `i`;
/// missing ones are empty).
pub fn curve_csv_events(rows: &[EpisodeResult], events: &[String]) -> String {
    let mut w = table::headless();
    let _ = w.write_record(CURVE_HEADER.split(','));
    for (i, r) in rows.iter().enumerate() {
        write_curve_line(&mut w, r, events.get(i).map_or("", String::as_str));
    }
    // Into memory, of numbers and plain strings: nothing fails.
    String::from_utf8(table::finish(w).unwrap_or_default()).unwrap_or_default()
}

/// Writes row `r` of `curve.csv` with its `event` into `w` (the line's end included).
pub fn write_curve_line<W: std::io::Write>(w: &mut csv::Writer<W>, r: &EpisodeResult, event: &str) {
    // Events are our own words; keep the CSV plain (never quoted) whatever they say.
    let plain: Cow<'_, str> = if event.contains([',', '"', '\n', '\r']) {
        event
            .chars()
            .filter(|c| !matches!(c, ',' | '"' | '\n' | '\r'))
            .collect::<String>()
            .into()
    } else {
        event.into()
    };
    // Into memory, of numbers and a plain string: nothing to fail.
    let _ = w.serialize(r.curve_line(&plain));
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
    let rows: Vec<CurveRow> = table::from_bytes(bytes, name)?;
    Ok(unzip_curve(rows))
}

/// A row of `timings.csv` (the seconds printed to the digits of their row).
#[derive(Clone, Debug, Default, Serialize)]
struct TimingLine {
    what: &'static str,
    seconds: String,
}

/// A row of `timings.csv` as it is read.
#[derive(Clone, Debug, Deserialize)]
struct TimingRecord {
    what: String,
    seconds: f64,
}

/// `timings.csv`'s text: the run's `seconds` in all and per episode (of `episodes`).
pub fn timings_csv(seconds: f64, episodes: usize) -> String {
    let rows = [
        TimingLine {
            what: "total",
            seconds: format!("{seconds:.6}"),
        },
        TimingLine {
            what: "per_episode",
            seconds: format!("{:.9}", seconds / episodes.max(1) as f64),
        },
    ];
    // Into memory, of numbers and our own words: nothing fails.
    table::to_string(rows).unwrap_or_default()
}

/// The total seconds of the `timings.csv` at `path`, if it reads.
pub fn read_total_seconds(path: &Path) -> Option<f64> {
    let bytes = std::fs::read(path).ok()?;
    table::from_bytes::<TimingRecord>(&bytes, &path.display().to_string())
        .ok()?
        .into_iter()
        .find(|r| r.what == "total")
        .map(|r| r.seconds)
}

/// Mean of the rewards of `rows`.
pub fn mean_reward(rows: &[EpisodeResult]) -> f64 {
    if rows.is_empty() {
        return 0.0;
    }
    rows.iter().map(|r| r.reward).sum::<f64>() / rows.len() as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_curve_header_is_the_rows_fields() {
        let h = table::header::<CurveLine>().expect("header");
        assert_eq!(h.iter().collect::<Vec<_>>().join(","), CURVE_HEADER);
    }

    #[test]
    fn rows_print_as_before_and_read_back() {
        let rows = [
            EpisodeResult {
                episode: 0,
                modules: 6,
                reward: 1.0,
                moves: 10,
                failed: 2,
            },
            EpisodeResult {
                episode: 1,
                modules: 6,
                reward: 0.1 + 0.2,
                moves: 0,
                failed: 0,
            },
        ];
        let events = ["".to_string(), "agent-3-died:\"inert\",\nx".to_string()];
        let text = curve_csv_events(&rows, &events);
        assert_eq!(
            text,
            format!(
                "{CURVE_HEADER}\n0,6,1,10,2,\n1,6,{},0,0,agent-3-died:inertx\n",
                0.1 + 0.2
            )
        );
        let (back, ev) = parse_curve(text.as_bytes(), "c").expect("reads");
        assert_eq!(back, rows);
        assert_eq!(ev, ["", "agent-3-died:inertx"]);
        // Curves from before the `event` column read too.
        let (old, ev) =
            parse_curve(b"episode,modules,reward,moves,failed\n0,6,1,10,2\n", "c").expect("reads");
        assert_eq!(old, rows[..1]);
        assert_eq!(ev, [""]);
        let e = parse_curve(
            b"episode,modules,reward,moves,failed\n0,6,x,10,2\n",
            "c.csv",
        )
        .expect_err("bad reward");
        assert!(
            format!("{e:#}").starts_with("c.csv: line 2: column 3"),
            "{e:#}"
        );
    }
}
