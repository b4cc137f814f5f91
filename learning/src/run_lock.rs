//! One run per directory, and no run silently overwritten.
//!
//! `train`, `swarm` and `experiment` claim their output directory for their whole life:
//! an `flock` on `DIR/run.lock`, a file that records the holder (pid, start time, command
//! line) for the message a second run gets. The kernel drops the lock when its holder
//! dies, however it dies, so the lock file of a killed run is recognised as stale and
//! taken over (and said so in the log). The holder deletes the file when it is done.
//!
//! A fresh `train` or `swarm` refuses a directory that holds a run (any of
//! [`RUN_MARKERS`]) unless told `--force`, which removes that run's files first
//! ([`RUN_FILES`], nothing else); `--resume DIR` continues it. A fresh `experiment`
//! refuses a directory that holds an experiment's outputs (its `experiment.txt` or
//! `runs.csv`, or a `<condition>/run-NN` directory) unless `--force`, which removes them
//! first; `--replot` reads them and writes only the CSVs and plots again.
//!
//! The lock is advisory and local: it holds between processes of one host on a local
//! file system (not across NFS clients).

use crate::output::RunDir;
use anyhow::{bail, Context, Result};
use rustix::fs::{flock, FlockOperation};
use rustix::io::Errno;
use shared::transport::stamp::ProcessStamp;
use std::io::{Read, Seek, Write};
use std::path::{Path, PathBuf};

/// The lock file in a run directory.
pub const LOCK_FILE: &str = "run.lock";

/// Files whose presence means a directory holds a run.
pub const RUN_MARKERS: &[&str] = &["run.toml", "curve.csv", "checkpoint.bin", "policy.bin"];

/// Everything a `train` or `swarm` run writes into its directory (what `--force`
/// removes).
pub const RUN_FILES: &[&str] = &[
    "run.toml",
    "curve.csv",
    "checkpoint.bin",
    "policy.bin",
    "timings.csv",
    "stages.csv",
    crate::output::RUN_ID_FILE,
    "policies",
    "logs",
];

/// Files whose presence means a directory holds an experiment's outputs.
const EXPERIMENT_MARKERS: &[&str] = &["experiment.txt", "runs.csv"];

/// A held lock on a run directory; released (and its file deleted) on drop.
#[derive(Debug)]
pub struct RunLock {
    file: std::fs::File,
    path: PathBuf,
}

/// Who holds (or held) a lock, as its file says.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Holder {
    pub pid: Option<u32>,
    pub start: Option<u64>,
    pub since_unix: Option<u64>,
    pub command: String,
}

impl Holder {
    fn me() -> Holder {
        let stamp = ProcessStamp::me();
        Holder {
            pid: Some(stamp.pid),
            start: Some(stamp.start),
            since_unix: std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .ok()
                .map(|d| d.as_secs()),
            command: std::env::args().collect::<Vec<_>>().join(" "),
        }
    }

    fn to_text(&self) -> String {
        let opt = |v: Option<u64>| v.map_or(String::new(), |v| v.to_string());
        format!(
            "pid={}\nstart={}\nsince={}\ncommand={}\n",
            opt(self.pid.map(u64::from)),
            opt(self.start),
            opt(self.since_unix),
            self.command.replace('\n', " ")
        )
    }

    fn parse(text: &str) -> Holder {
        let mut h = Holder::default();
        for line in text.lines() {
            match line.split_once('=') {
                Some(("pid", v)) => h.pid = v.parse().ok(),
                Some(("start", v)) => h.start = v.parse().ok(),
                Some(("since", v)) => h.since_unix = v.parse().ok(),
                Some(("command", v)) => h.command = v.to_string(),
                _ => {}
            }
        }
        h
    }

    /// `pid 123 (coordinator swarm --out x), started 12 s ago`.
    fn describe(&self) -> String {
        let mut s = match self.pid {
            Some(p) => format!("pid {p}"),
            None => "an unknown process".to_string(),
        };
        if !self.command.is_empty() {
            s.push_str(&format!(" (`{}`)", self.command));
        }
        if let Some(t) = self.since_unix {
            let now = std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(t, |d| d.as_secs());
            s.push_str(&format!(", started {} s ago", now.saturating_sub(t)));
        }
        s
    }

    fn alive(&self) -> bool {
        match (self.pid, self.start) {
            (Some(pid), Some(start)) => ProcessStamp { pid, start }.is_alive(),
            (Some(pid), None) => ProcessStamp { pid, start: 0 }.is_alive(),
            _ => false,
        }
    }
}

fn inode(m: &std::fs::Metadata) -> (u64, u64) {
    use std::os::unix::fs::MetadataExt;
    (m.dev(), m.ino())
}

impl RunLock {
    /// Takes `dir`'s lock, or fails naming the run that holds it.
    pub fn acquire(dir: &Path) -> Result<RunLock> {
        let path = dir.join(LOCK_FILE);
        // The holder deletes the file on release: a lock won on a file that is no longer
        // at `path` is worthless, so open again.
        for _ in 0..100 {
            let mut file = std::fs::OpenOptions::new()
                .read(true)
                .write(true)
                .create(true)
                .truncate(false)
                .open(&path)
                .with_context(|| format!("opening the lock file {}", path.display()))?;
            if let Err(err) = flock(&file, FlockOperation::NonBlockingLockExclusive) {
                if err != Errno::WOULDBLOCK {
                    return Err(std::io::Error::from(err))
                        .with_context(|| format!("locking {}", path.display()));
                }
                let mut text = String::new();
                let _ = file.read_to_string(&mut text);
                bail!(
                    "{} is in use by another run ({}; lock {}): wait for it to end or choose another directory",
                    dir.display(),
                    Holder::parse(&text).describe(),
                    path.display()
                );
            }
            let same = match (file.metadata(), std::fs::metadata(&path)) {
                (Ok(a), Ok(b)) => inode(&a) == inode(&b),
                _ => false,
            };
            if !same {
                continue;
            }
            let mut text = String::new();
            file.read_to_string(&mut text)
                .with_context(|| format!("reading {}", path.display()))?;
            let old = Holder::parse(&text);
            if old.pid.is_some() {
                if old.alive() {
                    tracing::warn!(
                        lock = %path.display(),
                        "the lock's holder {} still runs but holds no lock (a file system without flock?); taking it",
                        old.describe()
                    );
                } else {
                    tracing::warn!(
                        lock = %path.display(),
                        "took over the stale lock of {}, which is no longer running",
                        old.describe()
                    );
                }
            }
            file.set_len(0)
                .and_then(|()| file.rewind())
                .and_then(|()| file.write_all(Holder::me().to_text().as_bytes()))
                .with_context(|| format!("writing {}", path.display()))?;
            return Ok(RunLock { file, path });
        }
        bail!("{}: the lock file keeps being replaced", path.display())
    }

    pub fn path(&self) -> &Path {
        &self.path
    }
}

impl Drop for RunLock {
    fn drop(&mut self) {
        // Deleted while still held: a process waiting on the old file sees it is gone.
        let still_ours = match (self.file.metadata(), std::fs::metadata(&self.path)) {
            (Ok(a), Ok(b)) => inode(&a) == inode(&b),
            _ => false,
        };
        if still_ours {
            let _ = std::fs::remove_file(&self.path);
        }
    }
}

/// What a run directory is claimed for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Intent {
    /// A new run: refuses a directory holding a run unless `force` (which removes it).
    Fresh { force: bool },
    /// Going on with the run the directory holds.
    Resume,
}

/// A run directory claimed for a run's life.
pub struct Claim {
    pub dir: RunDir,
    pub lock: RunLock,
}

impl std::fmt::Debug for Claim {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Claim")
            .field("dir", &self.dir.dir)
            .field("lock", &self.lock)
            .finish()
    }
}

/// Which of `names` are in `dir`.
fn present(dir: &Path, names: &[&str]) -> Vec<String> {
    names
        .iter()
        .filter(|n| dir.join(n).exists())
        .map(|n| n.to_string())
        .collect()
}

/// A line saying what run `dir` holds: its files, and how far its curve goes.
fn describe_run(dir: &Path, found: &[String]) -> String {
    let mut s = found.join(", ");
    if let Ok(text) = std::fs::read_to_string(dir.join("curve.csv")) {
        let rows = text.lines().count().saturating_sub(1);
        s.push_str(&format!("; curve.csv has {rows} episodes"));
    }
    s
}

/// Removes what a killed writer left: `.NAME.tmp.PID` files of
/// [`shared::policy_file::write_atomic`] (the caller holds the directory's lock, so no
/// one else writes there).
fn remove_temp_files(dir: &Path) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        if name.starts_with('.') && name.contains(".tmp.") {
            match std::fs::remove_file(e.path()) {
                Ok(()) => {
                    tracing::info!(file = %e.path().display(), "removed a stale temporary file")
                }
                Err(err) => {
                    tracing::debug!(file = %e.path().display(), error = %err, "could not remove")
                }
            }
        }
    }
}

/// Claims `out` for a `train` or `swarm` run (see the module docs).
pub fn claim(out: &Path, intent: Intent) -> Result<Claim> {
    if intent == Intent::Resume && !out.is_dir() {
        bail!("--resume {}: no such directory", out.display());
    }
    let dir = RunDir::create(out)?;
    let lock = RunLock::acquire(out)?;
    remove_temp_files(out);
    if let Intent::Fresh { force } = intent {
        let found = present(out, RUN_MARKERS);
        if !found.is_empty() {
            let what = describe_run(out, &found);
            if !force {
                bail!(
                    "{} already holds a run ({what}): --resume {} continues it, --force replaces it, or choose another --out",
                    out.display(),
                    out.display()
                );
            }
            remove_listed(out, RUN_FILES)?;
            tracing::warn!(
                "--force: removed the run that was in {} ({what})",
                out.display()
            );
        }
    }
    Ok(Claim { dir, lock })
}

fn remove_listed(dir: &Path, names: &[&str]) -> Result<()> {
    for n in names {
        let p = dir.join(n);
        let r = if p.is_dir() {
            std::fs::remove_dir_all(&p)
        } else {
            std::fs::remove_file(&p)
        };
        match r {
            Ok(()) => {}
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(e) => return Err(e).with_context(|| format!("--force: removing {}", p.display())),
        }
    }
    Ok(())
}

/// The condition directories of an experiment in `out`: those holding a `run-NN` run.
fn condition_dirs(out: &Path) -> Vec<PathBuf> {
    let Ok(entries) = std::fs::read_dir(out) else {
        return Vec::new();
    };
    let mut v: Vec<PathBuf> = entries
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.is_dir() && p.join("run-00").is_dir())
        .collect();
    v.sort();
    v
}

/// Claims `out` for `coordinator experiment` (see the module docs): `replot` reads the
/// runs there and refuses nothing; otherwise an `out` holding an experiment is refused
/// unless `force`, which removes its outputs (its condition directories, its CSVs, PNGs
/// and experiment.txt) first.
pub fn claim_experiment(out: &Path, force: bool, replot: bool) -> Result<RunLock> {
    if replot && !out.is_dir() {
        bail!(
            "--replot: {} does not exist (no runs to draw)",
            out.display()
        );
    }
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let lock = RunLock::acquire(out)?;
    if replot {
        return Ok(lock);
    }
    let mut found = present(out, EXPERIMENT_MARKERS);
    let conditions = condition_dirs(out);
    found.extend(
        conditions
            .iter()
            .filter_map(|p| p.file_name())
            .map(|n| format!("{}/", n.to_string_lossy())),
    );
    if found.is_empty() {
        return Ok(lock);
    }
    if !force {
        bail!(
            "{} already holds an experiment's outputs ({}): --force replaces them, --replot draws them again, or choose another --out",
            out.display(),
            found.join(", ")
        );
    }
    for d in &conditions {
        std::fs::remove_dir_all(d).with_context(|| format!("--force: removing {}", d.display()))?;
    }
    if let Ok(entries) = std::fs::read_dir(out) {
        for e in entries.flatten() {
            let p = e.path();
            let ours = p
                .extension()
                .is_some_and(|x| x == "csv" || x == "png" || x == "gif")
                || p.file_name().is_some_and(|n| n == "experiment.txt");
            if ours && p.is_file() {
                std::fs::remove_file(&p)
                    .with_context(|| format!("--force: removing {}", p.display()))?;
            }
        }
    }
    tracing::warn!(
        "--force: removed the experiment outputs that were in {} ({})",
        out.display(),
        found.join(", ")
    );
    Ok(lock)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(tag: &str) -> PathBuf {
        let p = std::env::temp_dir().join(format!(
            "srmr-runlock-{tag}-{}",
            shared::transport::unique_run_id("t")
        ));
        let _ = std::fs::remove_dir_all(&p);
        std::fs::create_dir_all(&p).expect("scratch");
        p
    }

    #[test]
    fn a_second_lock_is_refused_naming_the_holder_and_the_file_goes_on_release() {
        let d = scratch("second");
        let lock = RunLock::acquire(&d).expect("first");
        let err = RunLock::acquire(&d).expect_err("second").to_string();
        assert!(err.contains("in use by another run"), "{err}");
        assert!(
            err.contains(&format!("pid {}", std::process::id())),
            "{err}"
        );
        assert!(d.join(LOCK_FILE).exists());
        drop(lock);
        assert!(!d.join(LOCK_FILE).exists());
        drop(RunLock::acquire(&d).expect("free again"));
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn a_stale_lock_file_of_a_dead_process_is_taken_over() {
        let d = scratch("stale");
        let mut child = std::process::Command::new("true").spawn().expect("true");
        let stamp = ProcessStamp::of(child.id());
        child.wait().expect("wait");
        let dead = Holder {
            pid: Some(stamp.map_or(child.id(), |s| s.pid)),
            start: Some(stamp.map_or(1, |s| s.start)),
            since_unix: Some(1),
            command: "coordinator train --out x".into(),
        };
        assert!(!dead.alive());
        std::fs::write(d.join(LOCK_FILE), dead.to_text()).expect("write");
        let lock = RunLock::acquire(&d).expect("stale lock taken over");
        let text = std::fs::read_to_string(lock.path()).expect("read");
        assert_eq!(Holder::parse(&text).pid, Some(std::process::id()));
        drop(lock);
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn a_fresh_run_refuses_a_directory_holding_a_run_unless_forced() {
        let d = scratch("fresh");
        std::fs::write(d.join("run.toml"), "x").expect("write");
        std::fs::write(d.join("curve.csv"), "h\n1\n2\n").expect("write");
        std::fs::write(d.join("notes.txt"), "mine").expect("write");
        std::fs::write(d.join(".curve.csv.tmp.1"), "half").expect("write");
        let err = claim(&d, Intent::Fresh { force: false })
            .expect_err("refused")
            .to_string();
        assert!(err.contains("already holds a run"), "{err}");
        assert!(err.contains("curve.csv has 2 episodes"), "{err}");
        assert!(err.contains("--force"), "{err}");
        assert!(d.join("run.toml").exists());
        let c = claim(&d, Intent::Resume).expect("resume");
        drop(c);
        assert!(!d.join(".curve.csv.tmp.1").exists());
        let c = claim(&d, Intent::Fresh { force: true }).expect("forced");
        assert!(!d.join("run.toml").exists() && !d.join("curve.csv").exists());
        assert!(
            d.join("notes.txt").exists(),
            "--force removes the run's files only"
        );
        drop(c);
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn an_experiment_directory_is_refused_unless_forced_or_replotted() {
        let d = scratch("exp");
        std::fs::create_dir_all(d.join("gaps-6/run-00")).expect("mkdir");
        std::fs::write(d.join("gaps-6/run-00/curve.csv"), "x").expect("write");
        std::fs::write(d.join("summary.csv"), "x").expect("write");
        std::fs::write(d.join("keep.md"), "x").expect("write");
        let err = claim_experiment(&d, false, false)
            .expect_err("refused")
            .to_string();
        assert!(err.contains("gaps-6/"), "{err}");
        drop(claim_experiment(&d, false, true).expect("replot"));
        assert!(d.join("gaps-6").exists());
        drop(claim_experiment(&d, true, false).expect("forced"));
        assert!(!d.join("gaps-6").exists() && !d.join("summary.csv").exists());
        assert!(d.join("keep.md").exists());
        drop(claim_experiment(&d, false, false).expect("empty now"));
        let _ = std::fs::remove_dir_all(&d);
    }
}
