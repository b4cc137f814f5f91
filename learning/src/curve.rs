//! `curve.csv` as a run writes it: one row appended as each episode finishes (handed to
//! the kernel at least every [`FLUSH_EVERY`], and at every checkpoint, where it is also
//! synced to the disk), so that a checkpoint costs the same after 100 episodes and after
//! 1,000,000. A checkpoint records where the curve stood ([`CurveMark`]: its rows, its
//! length in bytes and the CRC-32 of those bytes); a resumed run checks the file against
//! the mark and cuts the rows written after it ([`CurveLog::open_at`]), and a swarm whose
//! world-server is restarted rolls it back the same way ([`CurveLog::rewind`]).

use crate::engine::EpisodeResult;
use crate::output::{write_curve_line, CURVE_HEADER};
use serde::{Deserialize, Serialize};
use std::fs::{File, OpenOptions};
use std::io::{BufWriter, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// The file name of a run's curve in its directory.
pub const FILE_NAME: &str = "curve.csv";

/// The longest a finished episode's row waits in the writer's buffer before it reaches
/// the file (a reader of a running run's curve is at most this far behind).
pub const FLUSH_EVERY: Duration = Duration::from_millis(250);

/// Where a curve stood: its first `bytes` bytes (the header and `rows` rows), whose
/// CRC-32 is `crc`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct CurveMark {
    pub rows: u32,
    pub bytes: u64,
    pub crc: u32,
}

impl CurveMark {
    /// The mark of a curve of no rows (its header only).
    pub fn empty() -> CurveMark {
        let header = format!("{CURVE_HEADER}\n");
        CurveMark {
            rows: 0,
            bytes: header.len() as u64,
            crc: crc32fast::hash(header.as_bytes()),
        }
    }

    /// The mark of the curve whose text is `text` and which has `rows` rows.
    pub fn of_text(text: &str, rows: u32) -> CurveMark {
        CurveMark {
            rows,
            bytes: text.len() as u64,
            crc: crc32fast::hash(text.as_bytes()),
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum CurveError {
    #[error("{path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("{path} is shorter than the checkpoint says ({have} bytes, the checkpoint's {rows} episodes need {need}): the curve was cut or replaced after the checkpoint")]
    Short {
        path: String,
        have: u64,
        need: u64,
        rows: u32,
    },
    #[error("{path} does not match the checkpoint (the checksum of its first {bytes} bytes, the checkpoint's {rows} episodes, differs): the curve was changed after the checkpoint")]
    Changed { path: String, bytes: u64, rows: u32 },
    #[error("{path}: {detail}")]
    Bad { path: String, detail: String },
}

/// A run's `curve.csv`, open for appending.
pub struct CurveLog {
    path: PathBuf,
    out: BufWriter<File>,
    /// The row being appended (its CSV text).
    line: Vec<u8>,
    hasher: crc32fast::Hasher,
    bytes: u64,
    rows: u32,
    flushed: Instant,
}

impl CurveLog {
    /// A new curve (header only) at `path`, replacing any file there.
    pub fn create(path: &Path) -> Result<CurveLog, CurveError> {
        let file = File::create(path).map_err(|source| io(path, source))?;
        let nothing = CurveMark {
            rows: 0,
            bytes: 0,
            crc: 0,
        };
        let mut log = CurveLog::on(path, file, nothing);
        log.write_raw(format!("{CURVE_HEADER}\n").as_bytes())?;
        Ok(log)
    }

    /// The curve at `path` from a checkpoint's `mark` on: the file must begin with the
    /// marked bytes (see [`check`]); what follows them (rows of episodes after the
    /// checkpoint, a row cut short by a crash) is cut off.
    pub fn open_at(path: &Path, mark: &CurveMark) -> Result<CurveLog, CurveError> {
        let file = OpenOptions::new()
            .write(true)
            .open(path)
            .map_err(|source| io(path, source))?;
        let have = file.metadata().map_err(|source| io(path, source))?.len();
        if have < mark.bytes {
            return Err(CurveError::Short {
                path: path.display().to_string(),
                have,
                need: mark.bytes,
                rows: mark.rows,
            });
        }
        if have > mark.bytes {
            tracing::info!(
                cut = have - mark.bytes,
                rows = mark.rows,
                "{}: the bytes after the checkpoint's rows cut off",
                path.display()
            );
        }
        let mut log = CurveLog::on(path, file, *mark);
        log.rewind(mark)?;
        Ok(log)
    }

    /// A curve written anew from `rows` (and their events): a resumed checkpoint of a
    /// format that held the curve itself.
    pub fn rewrite(
        path: &Path,
        rows: &[EpisodeResult],
        events: &[String],
    ) -> Result<CurveLog, CurveError> {
        let mut log = CurveLog::create(path)?;
        for (i, r) in rows.iter().enumerate() {
            log.append(r, events.get(i).map_or("", String::as_str))?;
        }
        Ok(log)
    }

    fn on(path: &Path, file: File, at: CurveMark) -> CurveLog {
        CurveLog {
            path: path.to_path_buf(),
            out: BufWriter::with_capacity(64 * 1024, file),
            line: Vec::with_capacity(128),
            hasher: crc32fast::Hasher::new_with_initial_len(at.crc, at.bytes),
            bytes: at.bytes,
            rows: at.rows,
            flushed: Instant::now(),
        }
    }

    fn write_raw(&mut self, text: &[u8]) -> Result<(), CurveError> {
        self.hasher.update(text);
        self.bytes += text.len() as u64;
        self.out
            .write_all(text)
            .map_err(|source| io(&self.path, source))
    }

    /// Appends episode `r`'s row with its `event` (empty when nothing happened); hands
    /// the buffer to the kernel when it has waited [`FLUSH_EVERY`].
    pub fn append(&mut self, r: &EpisodeResult, event: &str) -> Result<(), CurveError> {
        let mut line = std::mem::take(&mut self.line);
        line.clear();
        let mut w = csv::WriterBuilder::new()
            .has_headers(false)
            .buffer_capacity(256)
            .from_writer(&mut line);
        write_curve_line(&mut w, r, event);
        // Into memory: nothing fails.
        let _ = w.flush();
        drop(w);
        let written = self.write_raw(&line);
        self.line = line;
        written?;
        self.rows += 1;
        if self.flushed.elapsed() >= FLUSH_EVERY {
            self.flush()?;
        }
        Ok(())
    }

    /// Hands every row appended so far to the kernel (a crash of this process then loses
    /// none of them).
    pub fn flush(&mut self) -> Result<(), CurveError> {
        self.flushed = Instant::now();
        self.out.flush().map_err(|source| io(&self.path, source))
    }

    /// Where the curve stands now (nothing written).
    pub fn position(&self) -> CurveMark {
        CurveMark {
            rows: self.rows,
            bytes: self.bytes,
            crc: self.hasher.clone().finalize(),
        }
    }

    /// Every row so far flushed and synced to the disk (so that a checkpoint that
    /// records this mark finds them after a power cut too); the mark.
    pub fn mark(&mut self) -> Result<CurveMark, CurveError> {
        self.flush()?;
        self.out
            .get_ref()
            .sync_data()
            .map_err(|source| io(&self.path, source))?;
        Ok(self.position())
    }

    /// Cuts the curve back to `mark` (a position this curve passed) and goes on from
    /// there.
    pub fn rewind(&mut self, mark: &CurveMark) -> Result<(), CurveError> {
        self.flush()?;
        let f = self.out.get_mut();
        f.set_len(mark.bytes)
            .and_then(|_| f.seek(SeekFrom::End(0)).map(|_| ()))
            .map_err(|source| io(&self.path, source))?;
        self.hasher = crc32fast::Hasher::new_with_initial_len(mark.crc, mark.bytes);
        self.bytes = mark.bytes;
        self.rows = mark.rows;
        Ok(())
    }

    /// A second handle on the curve's file, for the checkpoint writer to sync it.
    pub fn sync_handle(&self) -> Result<File, CurveError> {
        self.out
            .get_ref()
            .try_clone()
            .map_err(|source| io(&self.path, source))
    }

    /// Rows in the curve.
    pub fn rows(&self) -> u32 {
        self.rows
    }
}

impl Drop for CurveLog {
    fn drop(&mut self) {
        if let Err(e) = self.out.flush() {
            tracing::warn!(error = %e, "{}: the last rows not written", self.path.display());
        }
    }
}

fn io(path: &Path, source: std::io::Error) -> CurveError {
    CurveError::Io {
        path: path.display().to_string(),
        source,
    }
}

/// Reads the curve at `path` up to a checkpoint's `mark` and checks it: the file begins
/// with the marked bytes (their length and checksum), which are a header and `mark.rows`
/// rows of episodes 0, 1, ... Nothing is written.
pub fn check(
    path: &Path,
    mark: &CurveMark,
) -> Result<(Vec<EpisodeResult>, Vec<String>), CurveError> {
    let bytes = std::fs::read(path).map_err(|source| io(path, source))?;
    let name = path.display().to_string();
    let need = usize::try_from(mark.bytes).unwrap_or(usize::MAX);
    let Some(head) = bytes.get(..need) else {
        return Err(CurveError::Short {
            path: name,
            have: bytes.len() as u64,
            need: mark.bytes,
            rows: mark.rows,
        });
    };
    if crc32fast::hash(head) != mark.crc {
        return Err(CurveError::Changed {
            path: name,
            bytes: mark.bytes,
            rows: mark.rows,
        });
    }
    let bad = |detail: String| CurveError::Bad {
        path: name.clone(),
        detail,
    };
    let (rows, events) =
        crate::output::parse_curve(head, &name).map_err(|e| bad(format!("{e:#}")))?;
    if rows.len() != mark.rows as usize {
        return Err(bad(format!(
            "{} rows where the checkpoint has {}",
            rows.len(),
            mark.rows
        )));
    }
    if let Some((i, r)) = rows
        .iter()
        .enumerate()
        .find(|(i, r)| r.episode != *i as u32)
    {
        return Err(bad(format!(
            "line {}: episode {} out of place",
            i + 2,
            r.episode
        )));
    }
    Ok((rows, events))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::output::curve_csv_events;

    fn row(e: u32) -> EpisodeResult {
        EpisodeResult {
            episode: e,
            modules: 4,
            reward: f64::from(e) * 0.25 - 1.0,
            moves: u64::from(e) * 3,
            failed: u64::from(e % 3),
        }
    }

    fn event(e: u32) -> String {
        if e % 7 == 3 {
            "agent-1-died;inert".into()
        } else {
            String::new()
        }
    }

    fn scratch(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("srmr-curve-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).expect("scratch dir");
        d.join(FILE_NAME)
    }

    /// The appended curve is the text the whole-curve writer makes, and its marks are
    /// the marks of that text at every row.
    #[test]
    fn an_appended_curve_is_the_written_one_and_its_marks_fit() {
        let path = scratch("append");
        let rows: Vec<EpisodeResult> = (0..50).map(row).collect();
        let events: Vec<String> = (0..50).map(event).collect();
        let mut log = CurveLog::create(&path).expect("create");
        assert_eq!(log.position(), CurveMark::empty());
        for (i, r) in rows.iter().enumerate() {
            log.append(r, &events[i]).expect("append");
            let text = curve_csv_events(&rows[..=i], &events[..=i]);
            assert_eq!(log.position(), CurveMark::of_text(&text, i as u32 + 1));
        }
        let m = log.mark().expect("mark");
        let text = curve_csv_events(&rows, &events);
        assert_eq!(std::fs::read_to_string(&path).expect("read"), text);
        assert_eq!(check(&path, &m).expect("checks"), (rows, events));
    }

    /// A checkpoint's mark, more rows after it and a row cut short (a crash): opened at
    /// the mark the curve is cut back and goes on as if nothing had been written after.
    #[test]
    fn opened_at_a_mark_the_rows_after_it_are_cut_and_the_curve_goes_on() {
        let path = scratch("open");
        let rows: Vec<EpisodeResult> = (0..30).map(row).collect();
        let events: Vec<String> = (0..30).map(event).collect();
        let mut log = CurveLog::create(&path).expect("create");
        for r in &rows[..12] {
            log.append(r, &event(r.episode)).expect("append");
        }
        let m = log.mark().expect("mark");
        for r in &rows[12..20] {
            log.append(r, &event(r.episode)).expect("append");
        }
        drop(log);
        let mut f = OpenOptions::new().append(true).open(&path).expect("open");
        f.write_all(b"20,4,0.5,1").expect("half a row");
        drop(f);
        assert_eq!(check(&path, &m).expect("checks").0, rows[..12].to_vec());
        let mut log = CurveLog::open_at(&path, &m).expect("open at");
        for r in &rows[12..] {
            log.append(r, &event(r.episode)).expect("append");
        }
        drop(log);
        assert_eq!(
            std::fs::read_to_string(&path).expect("read"),
            curve_csv_events(&rows, &events)
        );
    }

    #[test]
    fn rewound_the_curve_is_as_it_was_at_the_mark() {
        let path = scratch("rewind");
        let rows: Vec<EpisodeResult> = (0..20).map(row).collect();
        let mut log = CurveLog::create(&path).expect("create");
        for r in &rows[..5] {
            log.append(r, "").expect("append");
        }
        let m = log.position();
        for r in &rows[5..15] {
            log.append(r, "x").expect("append");
        }
        log.rewind(&m).expect("rewind");
        assert_eq!(log.position(), m);
        for r in &rows[5..] {
            log.append(r, "").expect("append");
        }
        let end = log.mark().expect("mark");
        assert_eq!(
            std::fs::read_to_string(&path).expect("read"),
            curve_csv_events(&rows, &[])
        );
        assert_eq!(check(&path, &end).expect("checks").0, rows);
    }

    /// A curve shorter than the mark, or changed within it, is refused by name.
    #[test]
    fn a_curve_that_does_not_fit_its_mark_is_refused() {
        let path = scratch("refuse");
        let mut log = CurveLog::create(&path).expect("create");
        for e in 0..10 {
            log.append(&row(e), "").expect("append");
        }
        let m = log.mark().expect("mark");
        drop(log);
        let text = std::fs::read_to_string(&path).expect("read");
        std::fs::write(&path, &text[..text.len() - 3]).expect("cut");
        let e = check(&path, &m).expect_err("short");
        assert!(matches!(e, CurveError::Short { .. }), "{e}");
        assert!(e.to_string().contains(FILE_NAME), "{e}");
        assert!(matches!(
            CurveLog::open_at(&path, &m),
            Err(CurveError::Short { .. })
        ));
        std::fs::write(&path, text.replacen("4,", "5,", 1)).expect("change");
        let e = check(&path, &m).expect_err("changed");
        assert!(matches!(e, CurveError::Changed { .. }), "{e}");
    }
}
