//! The engine's trace of a run: every turn of its synchronous episodes (episode, round,
//! module, what the module observed, the action its learner chose, whether it moved), in
//! the world's turn order, beside the run's `curve.csv` rows.
//!
//! The Python environment's tests (`python/tests/test_engine_trace.py`) replay the
//! engine's actions from the traces committed in `tests/fixtures/engine-trace/<case>/`
//! (`run.toml`, `trace.csv`, `curve.csv`) and must see the same turn order, observations
//! and moves, and get the same rewards. The test below checks that every committed trace is
//! still what the engine plays, so the fixtures cannot go stale; after a deliberate change
//! of the engine's behaviour, rewrite them with
//! `SRMR_BLESS_TRACES=1 cargo test --release -p learning trace::`.

use crate::engine::{Engine, EngineError, EpisodeResult, TurnRecord};
use crate::table;
use shared::config::{Execution, RunConfig};

/// A run's trace, as the text of its two files.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Trace {
    /// `trace.csv`: one row per module turn.
    pub turns: String,
    /// `curve.csv`: one row per episode (the engine's own rows).
    pub curve: String,
}

#[derive(Debug, thiserror::Error)]
pub enum TraceError {
    #[error(transparent)]
    Engine(#[from] EngineError),
    #[error("field `execution`: only synchronous episodes have turns to trace")]
    Async,
    #[error("field `algorithm`: IGAPS changes the robot between stages; trace one stage")]
    Igaps,
    #[error("writing the trace: {0}")]
    Csv(#[from] csv::Error),
}

/// Runs `cfg` (every episode, learning as `coordinator train` does) and records it.
pub fn trace(cfg: &RunConfig) -> Result<Trace, TraceError> {
    if cfg.execution != Execution::Sync {
        return Err(TraceError::Async);
    }
    if agent::learners::of(cfg.algorithm).staged() {
        return Err(TraceError::Igaps);
    }
    let mut engine = Engine::new(cfg)?;
    // Into memory, of numbers: nothing fails.
    let mut turns = table::writer::<TurnRecord>()?;
    let mut curve = table::writer::<EpisodeResult>()?;
    for _ in 0..cfg.episodes {
        let r = engine.run_episode_traced(|t| {
            let _ = turns.serialize(t);
        });
        let _ = curve.serialize(r);
    }
    let text = |w| -> Result<String, TraceError> {
        Ok(String::from_utf8(table::finish(w)?).unwrap_or_default())
    };
    Ok(Trace {
        turns: text(turns)?,
        curve: text(curve)?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::{Path, PathBuf};

    fn fixtures() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/fixtures/engine-trace")
    }

    /// Writes `text` to `path` through a temporary file and a rename.
    fn write_atomically(path: &Path, text: &str) {
        let tmp = path.with_extension("csv.tmp");
        std::fs::write(&tmp, text).expect("write the new fixture");
        std::fs::rename(&tmp, path).expect("rename the new fixture");
    }

    #[test]
    fn the_committed_traces_are_what_the_engine_plays() {
        let bless = std::env::var_os("SRMR_BLESS_TRACES").is_some();
        let mut cases: Vec<PathBuf> = std::fs::read_dir(fixtures())
            .expect("tests/fixtures/engine-trace")
            .map(|e| e.expect("directory entry").path())
            .filter(|p| p.join("run.toml").is_file())
            .collect();
        cases.sort();
        assert!(cases.len() >= 4, "trace fixtures: {cases:?}");
        for case in cases {
            let cfg = RunConfig::load(&case.join("run.toml")).expect("run.toml");
            let t = trace(&cfg).expect("trace");
            let rows = t.turns.lines().count() - 1;
            assert_eq!(
                rows,
                (cfg.episodes * cfg.steps) as usize
                    * world::format::initial_lattice(&cfg.robot)
                        .expect("robot")
                        .module_count(),
                "{}: one row per module turn",
                case.display()
            );
            for (name, text) in [("trace.csv", &t.turns), ("curve.csv", &t.curve)] {
                let path = case.join(name);
                if bless {
                    write_atomically(&path, text);
                    continue;
                }
                let committed = std::fs::read_to_string(&path)
                    .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
                assert!(
                    committed == *text,
                    "{} is not what the engine plays now; if the engine's behaviour changed on \
                     purpose, rewrite it: SRMR_BLESS_TRACES=1 cargo test --release -p learning trace::",
                    path.display()
                );
            }
        }
    }

    #[test]
    fn a_trace_follows_the_world_order_and_matches_the_curve() {
        let mut cfg = RunConfig::default();
        cfg.robot.modules = Some(4);
        cfg.episodes = 3;
        cfg.steps = 5;
        let t = trace(&cfg).expect("trace");
        let rows: Vec<Vec<i64>> = t
            .turns
            .lines()
            .skip(1)
            .map(|l| l.split(',').map(|f| f.parse().expect("number")).collect())
            .collect();
        assert_eq!(rows.len(), 3 * 5 * 4);
        // Each round is a permutation of the modules.
        for round in rows.chunks(4) {
            let mut m: Vec<i64> = round.iter().map(|r| r[2]).collect();
            m.sort();
            assert_eq!(m, vec![0, 1, 2, 3]);
        }
        // The curve's moves are the trace's moved turns.
        for (e, line) in t.curve.lines().skip(1).enumerate() {
            let moves: u64 = line.split(',').nth(3).expect("moves").parse().expect("n");
            let moved = rows
                .iter()
                .filter(|r| r[0] == e as i64 && r[5] == 1)
                .count() as u64;
            assert_eq!(moves, moved, "episode {e}");
        }
        let mut a = cfg.clone();
        a.execution = Execution::Async;
        assert!(matches!(trace(&a), Err(TraceError::Async)));
    }
}
