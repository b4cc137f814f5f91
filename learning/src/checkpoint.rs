//! Checkpoints of a run: every policy, every random generator's state (each module's
//! stream and the world's) and where the curve stood (`curve.csv`'s rows, length and
//! checksum: [`CurveMark`]), after a whole number of episodes, in one versioned,
//! checksummed file written atomically and durably (`checkpoint.bin` in the run
//! directory). Its size does not grow with the run: the curve itself is in `curve.csv`,
//! appended as episodes finish ([`crate::curve`]); a resumed run cuts it back to the mark.
//! Format versions 1 and 2 held the curve itself; they still read ([`Checkpoint::load_with_curve`]).
//!
//! Learner state: between episodes a GAPS learner is its parameters (the counters restart
//! at each episode, the sampler's cache is rebuilt from the parameters and the episode's
//! beta, which the schedule gives from the episode number), so the policies are all of it.
//!
//! Layout: the 8-byte magic `SRMRCKP\0`, the format version (u16 LE), the body length
//! (u64 LE), the body (bincode 2 of [`Checkpoint`]) and the CRC-32 of the body (u32 LE).

use crate::curve::CurveMark;
use crate::engine::EpisodeResult;
use crate::output::curve_csv_events;
use serde::{Deserialize, Serialize};
use std::path::Path;

pub const MAGIC: &[u8; 8] = b"SRMRCKP\0";
/// 3: the curve's mark in place of the curve (2: the inert modules and restarts; 1: the
/// first).
pub const FORMAT_VERSION: u16 = 3;
/// The file name of a run's checkpoint in its directory.
pub const FILE_NAME: &str = "checkpoint.bin";

/// One row of the curve, as format versions 1 and 2 saved it.
pub type Row = crate::output::CurveRow;

/// A run's state after `episodes_done` episodes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Checkpoint {
    /// The run's configuration (`run.toml` text): a resumed run must be the same run.
    pub config_toml: String,
    /// Episodes done (the next episode's index).
    pub episodes_done: u32,
    /// Policy files' bytes (`shared::policy_file` format): one (pooled) or one per module.
    pub policies: Vec<Vec<u8>>,
    /// Each module's random stream (`shared::rng::save_state`), by module id.
    pub module_rngs: Vec<Vec<u8>>,
    /// The world's random stream.
    pub world_rng: Vec<u8>,
    /// Where `curve.csv` stood: its first `curve.bytes` bytes are the header and one row
    /// per episode done. (Format version 3; versions 1 and 2 held the rows.)
    pub curve: CurveMark,
    /// Modules that are passive blocks (their agent failed and was not restarted): a
    /// resumed swarm keeps them so. (Format version 2; version 1 had none.)
    pub inert: Vec<u32>,
    /// Swarm: restarts so far, by module (a resumed run goes on with the budget left).
    /// Empty for the engine. (Format version 2.)
    pub restarts: Vec<u32>,
}

/// A checkpoint of format version 2 (the curve inside), still read.
#[derive(Deserialize)]
struct CheckpointV2 {
    config_toml: String,
    episodes_done: u32,
    policies: Vec<Vec<u8>>,
    module_rngs: Vec<Vec<u8>>,
    world_rng: Vec<u8>,
    curve: Vec<Row>,
    inert: Vec<u32>,
    restarts: Vec<u32>,
}

/// A checkpoint of format version 1 (before `inert`), still read.
#[derive(Deserialize)]
struct CheckpointV1 {
    config_toml: String,
    episodes_done: u32,
    policies: Vec<Vec<u8>>,
    module_rngs: Vec<Vec<u8>>,
    world_rng: Vec<u8>,
    curve: Vec<Row>,
}

impl From<CheckpointV1> for CheckpointV2 {
    fn from(c: CheckpointV1) -> CheckpointV2 {
        CheckpointV2 {
            config_toml: c.config_toml,
            episodes_done: c.episodes_done,
            policies: c.policies,
            module_rngs: c.module_rngs,
            world_rng: c.world_rng,
            curve: c.curve,
            inert: Vec::new(),
            restarts: Vec::new(),
        }
    }
}

impl CheckpointV2 {
    /// The checkpoint, its curve's mark that of the curve it held, and that curve.
    fn into_current(self) -> (Checkpoint, Vec<Row>) {
        let (rows, events) = unzip_rows(&self.curve);
        let mark = CurveMark::of_text(&curve_csv_events(&rows, &events), rows.len() as u32);
        (
            Checkpoint {
                config_toml: self.config_toml,
                episodes_done: self.episodes_done,
                policies: self.policies,
                module_rngs: self.module_rngs,
                world_rng: self.world_rng,
                curve: mark,
                inert: self.inert,
                restarts: self.restarts,
            },
            self.curve,
        )
    }
}

#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    #[error("{path}: cannot read: {source}")]
    Read {
        path: String,
        source: std::io::Error,
    },
    #[error("{path}: cannot write: {source}")]
    Write {
        path: String,
        source: std::io::Error,
    },
    #[error("{path}: not a checkpoint (bad magic)")]
    BadMagic { path: String },
    #[error("{path}: checkpoint format version {found}, this build reads version {expected}")]
    Version {
        path: String,
        found: u16,
        expected: u16,
    },
    #[error("{path}: truncated or damaged ({detail})")]
    Damaged { path: String, detail: String },
    #[error("{path}: {detail}")]
    Mismatch { path: String, detail: String },
    #[error("the checkpoint does not encode: {0}")]
    Encode(String),
}

impl Checkpoint {
    /// The state of run `cfg` after the episodes of the curve at `curve`: its learners'
    /// policies (policy file bytes), each module's stream and the world's; no module
    /// inert, no restart (the swarm sets those).
    pub fn after(
        cfg: &shared::config::RunConfig,
        curve: CurveMark,
        policies: Vec<Vec<u8>>,
        module_rngs: Vec<Vec<u8>>,
        world_rng: Vec<u8>,
    ) -> Checkpoint {
        Checkpoint {
            config_toml: cfg.to_toml(),
            episodes_done: curve.rows,
            policies,
            module_rngs,
            world_rng,
            curve,
            inert: Vec::new(),
            restarts: Vec::new(),
        }
    }

    /// The file's bytes. An encoding failure is an error, never an empty body (written,
    /// that would replace a good checkpoint with a damaged one).
    pub fn to_bytes(&self) -> Result<Vec<u8>, CheckpointError> {
        let body = bincode::serde::encode_to_vec(self, bincode::config::standard())
            .map_err(|e| CheckpointError::Encode(e.to_string()))?;
        Ok(shared::framed::frame(MAGIC, FORMAT_VERSION, &body))
    }

    /// Parses a checkpoint's bytes; `path` names it in errors. Checks the header, the
    /// checksum, and that its parts are consistent (generator states of the right size,
    /// policies that decode, one curve row per episode done).
    pub fn from_bytes(bytes: &[u8], path: &str) -> Result<Checkpoint, CheckpointError> {
        Ok(Self::from_bytes_with_curve(bytes, path)?.0)
    }

    /// As [`Checkpoint::from_bytes`]; with the curve a checkpoint of format version 1 or
    /// 2 holds (a version 3 checkpoint only marks where `curve.csv` stood).
    pub fn from_bytes_with_curve(
        bytes: &[u8],
        path: &str,
    ) -> Result<(Checkpoint, Option<Vec<Row>>), CheckpointError> {
        let damaged = |detail: String| CheckpointError::Damaged {
            path: path.to_string(),
            detail,
        };
        use shared::framed::FrameError;
        // Versions 1 and 2 are still read; any other version than ours is refused by
        // `unframe`.
        let version = match bytes.get(8..10) {
            Some(&[v, 0]) if bytes.starts_with(MAGIC) && (v == 1 || v == 2) => u16::from(v),
            _ => FORMAT_VERSION,
        };
        let body = shared::framed::unframe(bytes, MAGIC, version).map_err(|e| match e {
            FrameError::BadMagic => CheckpointError::BadMagic {
                path: path.to_string(),
            },
            FrameError::Version { found } => CheckpointError::Version {
                path: path.to_string(),
                found,
                expected: FORMAT_VERSION,
            },
            FrameError::Damaged(detail) => damaged(detail),
        })?;
        let cfg = bincode::config::standard().with_limit::<{ 1 << 30 }>();
        let decoded = match version {
            1 => {
                bincode::serde::decode_from_slice::<CheckpointV1, _>(body, cfg).map(|(c, used)| {
                    let (c, rows) = CheckpointV2::from(c).into_current();
                    ((c, Some(rows)), used)
                })
            }
            2 => {
                bincode::serde::decode_from_slice::<CheckpointV2, _>(body, cfg).map(|(c, used)| {
                    let (c, rows) = c.into_current();
                    ((c, Some(rows)), used)
                })
            }
            _ => bincode::serde::decode_from_slice::<Checkpoint, _>(body, cfg)
                .map(|(c, used)| ((c, None), used)),
        };
        let ((c, old_curve), used) =
            decoded.map_err(|e| damaged(format!("body does not decode: {e}")))?;
        if used != body.len() {
            return Err(damaged("trailing bytes in body".into()));
        }
        let mismatch = |detail: String| CheckpointError::Mismatch {
            path: path.to_string(),
            detail,
        };
        for (i, s) in c.module_rngs.iter().chain([&c.world_rng]).enumerate() {
            if shared::rng::load_state(s).is_none() {
                return Err(mismatch(format!("generator state {i} is not one")));
            }
        }
        for (i, p) in c.policies.iter().enumerate() {
            shared::policy_file::PolicyFile::from_bytes(p, &format!("{path}: policy {i}"))
                .map_err(|e| mismatch(e.to_string()))?;
        }
        if let Some(&m) = c.inert.iter().find(|&&m| m as usize >= c.module_rngs.len()) {
            return Err(mismatch(format!(
                "inert module {m} of {} modules",
                c.module_rngs.len()
            )));
        }
        let rows = old_curve.as_ref().map_or(c.curve.rows as usize, Vec::len);
        let in_order = old_curve
            .as_ref()
            .is_none_or(|v| v.iter().enumerate().all(|(i, r)| r.episode == i as u32));
        if rows != c.episodes_done as usize || c.curve.rows != c.episodes_done || !in_order {
            return Err(mismatch(format!(
                "{rows} curve rows for {} episodes done",
                c.episodes_done
            )));
        }
        Ok((c, old_curve))
    }

    /// Writes atomically and durably (temporary file, fsync, rename, fsync of the
    /// directory): a crash mid-write, even a power cut, leaves the previous checkpoint
    /// whole.
    pub fn save(&self, path: &Path) -> Result<(), CheckpointError> {
        let bytes = self.to_bytes()?;
        shared::policy_file::write_durable(path, &bytes).map_err(|source| CheckpointError::Write {
            path: path.display().to_string(),
            source,
        })
    }

    pub fn load(path: &Path) -> Result<Checkpoint, CheckpointError> {
        Ok(Self::load_with_curve(path)?.0)
    }

    /// As [`Checkpoint::load`]; with the curve an old checkpoint holds (format version 1
    /// or 2), which a resumed run writes back to `curve.csv`.
    pub fn load_with_curve(path: &Path) -> Result<(Checkpoint, Option<Vec<Row>>), CheckpointError> {
        let bytes = std::fs::read(path).map_err(|source| CheckpointError::Read {
            path: path.display().to_string(),
            source,
        })?;
        Self::from_bytes_with_curve(&bytes, &path.display().to_string())
    }

    /// Refuses to resume a run with another configuration or robot size.
    pub fn expect_run(
        &self,
        config_toml: &str,
        modules: u32,
        path: &str,
    ) -> Result<(), CheckpointError> {
        if self.config_toml != config_toml {
            return Err(CheckpointError::Mismatch {
                path: path.to_string(),
                detail:
                    "the checkpoint is of a run with another configuration (compare its run.toml)"
                        .into(),
            });
        }
        if self.module_rngs.len() != modules as usize {
            return Err(CheckpointError::Mismatch {
                path: path.to_string(),
                detail: format!(
                    "the checkpoint has {} module streams, the run {modules} modules",
                    self.module_rngs.len()
                ),
            });
        }
        Ok(())
    }
}

/// The rows and events of a curve as format versions 1 and 2 saved it.
pub fn unzip_rows(curve: &[Row]) -> (Vec<EpisodeResult>, Vec<String>) {
    crate::output::unzip_curve(curve.iter().cloned())
}

/// Puts a checkpoint's state into a fresh engine of the same run.
pub fn restore_engine(
    engine: &mut crate::engine::Engine,
    ck: &Checkpoint,
    path: &str,
) -> anyhow::Result<()> {
    if ck.policies.len() != engine.learners.len() {
        anyhow::bail!(
            "{path}: {} policies in the checkpoint, the run has {} learners",
            ck.policies.len(),
            engine.learners.len()
        );
    }
    for (i, (l, bytes)) in engine.learners.iter_mut().zip(&ck.policies).enumerate() {
        l.restore_policy(bytes, &format!("{path}: policy {i}"))?;
    }
    engine
        .set_rng_states(&ck.module_rngs, &ck.world_rng)
        .map_err(|e| anyhow::anyhow!("{path}: {e}"))?;
    engine.episode = ck.episodes_done;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn old_curve() -> Vec<Row> {
        (0..2)
            .map(|e| Row {
                episode: e,
                modules: 3,
                reward: 0.5,
                moves: 4,
                failed: 1,
                event: if e == 1 {
                    "agent-2-died;inert".into()
                } else {
                    String::new()
                },
            })
            .collect()
    }

    fn sample() -> Checkpoint {
        let policy = agent::AnyPolicy::Table(agent::policy::TablePolicy::zeros(
            shared::ObservationModel::VonNeumann,
            shared::Action::COUNT,
        ));
        let (rows, events) = unzip_rows(&old_curve());
        Checkpoint {
            config_toml: "seed = 1\n".into(),
            episodes_done: 2,
            policies: vec![policy.to_file(0.5, "test").to_bytes()],
            module_rngs: (0..3)
                .map(|i| {
                    shared::rng::save_state(&shared::rng::stream(1, shared::rng::Stream::Module(i)))
                })
                .collect(),
            world_rng: shared::rng::save_state(&shared::rng::stream(1, shared::rng::Stream::World)),
            curve: CurveMark::of_text(&curve_csv_events(&rows, &events), 2),
            inert: vec![2],
            restarts: vec![0, 1, 0],
        }
    }

    /// Versions 1 and 2 held the curve: they read, with their curve, and the mark of the
    /// curve text a resumed run writes back from it.
    #[test]
    fn format_versions_1_and_2_still_read_with_their_curve() {
        let c = sample();
        #[derive(Serialize)]
        struct V1<'a> {
            config_toml: &'a str,
            episodes_done: u32,
            policies: &'a [Vec<u8>],
            module_rngs: &'a [Vec<u8>],
            world_rng: &'a [u8],
            curve: &'a [Row],
        }
        // Bincode writes a struct's fields one after the other: V1's, then V2's own.
        #[derive(Serialize)]
        struct V2<'a> {
            v1: V1<'a>,
            inert: &'a [u32],
            restarts: &'a [u32],
        }
        let curve = old_curve();
        let v1 = || V1 {
            config_toml: &c.config_toml,
            episodes_done: c.episodes_done,
            policies: &c.policies,
            module_rngs: &c.module_rngs,
            world_rng: &c.world_rng,
            curve: &curve,
        };
        fn enc<T: Serialize>(v: &T) -> Vec<u8> {
            bincode::serde::encode_to_vec(v, bincode::config::standard()).expect("encodes")
        }
        let body1 = enc(&v1());
        let body2 = enc(&V2 {
            v1: v1(),
            inert: &c.inert,
            restarts: &c.restarts,
        });
        let bytes = shared::framed::frame(MAGIC, 1, &body1);
        let back =
            Checkpoint::from_bytes_with_curve(&bytes, "old").expect("a version 1 checkpoint reads");
        let v1_back = Checkpoint {
            inert: Vec::new(),
            restarts: Vec::new(),
            ..c.clone()
        };
        assert_eq!(back, (v1_back, Some(curve.clone())));
        let bytes = shared::framed::frame(MAGIC, 2, &body2);
        let back =
            Checkpoint::from_bytes_with_curve(&bytes, "old").expect("a version 2 checkpoint reads");
        assert_eq!(back, (c.clone(), Some(curve)));
        // A version 3 checkpoint has no curve of its own.
        let b = c.to_bytes().expect("encodes");
        assert_eq!(b[8..10], 3u16.to_le_bytes());
        assert_eq!(
            Checkpoint::from_bytes_with_curve(&b, "new").expect("reads"),
            (c, None)
        );
        // Version 4 is from the future: refused by name.
        let future = shared::framed::frame(MAGIC, 4, &body1);
        let e = Checkpoint::from_bytes(&future, "new").expect_err("refused");
        assert!(matches!(e, CheckpointError::Version { found: 4, .. }));
        assert!(e.to_string().contains("format version 4"), "{e}");
    }

    /// A checkpoint whose mark disagrees with its episodes is refused.
    #[test]
    fn a_mark_of_another_length_is_refused() {
        let mut c = sample();
        c.curve.rows = 3;
        assert!(matches!(
            Checkpoint::from_bytes(&c.to_bytes().expect("encodes"), "x"),
            Err(CheckpointError::Mismatch { .. })
        ));
    }

    #[test]
    fn an_inert_module_out_of_range_is_refused() {
        let mut c = sample();
        c.inert = vec![7];
        assert!(matches!(
            Checkpoint::from_bytes(&c.to_bytes().expect("encodes"), "x"),
            Err(CheckpointError::Mismatch { .. })
        ));
    }

    #[test]
    fn round_trips_and_refuses_damage() {
        let c = sample();
        let b = c.to_bytes().expect("encodes");
        assert_eq!(Checkpoint::from_bytes(&b, "x").expect("decodes"), c);
        for cut in [0, 5, 12, b.len() - 1] {
            assert!(
                Checkpoint::from_bytes(&b[..cut], "x").is_err(),
                "cut at {cut}"
            );
        }
        let mut flipped = b.clone();
        flipped[30] ^= 0x40;
        assert!(matches!(
            Checkpoint::from_bytes(&flipped, "x"),
            Err(CheckpointError::Damaged { .. })
        ));
        let mut v = b.clone();
        v[8] = 9;
        assert!(matches!(
            Checkpoint::from_bytes(&v, "x"),
            Err(CheckpointError::Version { found: 9, .. })
        ));
        assert!(matches!(
            Checkpoint::from_bytes(b"SRMRPOL\0rest", "x"),
            Err(CheckpointError::BadMagic { .. })
        ));
        assert!(c.expect_run("seed = 2\n", 3, "x").is_err());
        assert!(c.expect_run("seed = 1\n", 4, "x").is_err());
        assert!(c.expect_run("seed = 1\n", 3, "x").is_ok());
    }

    proptest! {
        #[test]
        fn decoder_never_panics_on_garbage(bytes in prop::collection::vec(any::<u8>(), 0..300)) {
            let _ = Checkpoint::from_bytes(&bytes, "garbage");
        }

        #[test]
        fn decoder_never_panics_on_damaged_checkpoints(at in 0usize..400, byte: u8, cut in 0usize..400) {
            let mut b = sample().to_bytes().expect("encodes");
            let i = at % b.len();
            b[i] = byte;
            b.truncate(cut.max(i + 1).min(b.len()));
            let _ = Checkpoint::from_bytes(&b, "damaged");
        }
    }
}
