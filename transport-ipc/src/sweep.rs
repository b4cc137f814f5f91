//! Leaving nothing behind after a crash (iceoryx2 backend).
//!
//! * **Owner stamps.** A run id made by [`unique_run_id`](shared::transport::unique_run_id) begins
//!   with the [`ProcessStamp`] of the process that made it (the coordinator, or a test):
//!   its pid and its start time in clock ticks since boot (field 22 of `/proc/PID/stat`),
//!   written `<pid hex>p<start hex>`. The stamp is at most 16 characters, which
//!   [`run_prefix`](crate::run_prefix) keeps even when it shortens a long id, so the
//!   run's files tell whose they are; the start time tells a reused pid from the owner.
//! * **Last one out.** The world-server and the agents, as they leave, remove the run's
//!   files if no process of the run is alive any more ([`last_one_out`]): after the
//!   coordinator's `kill -9`, the parent-death signal makes them leave at once, and the
//!   last of them removes everything, the coordinator's dead node included.
//! * **Sweep.** Every coordinator start removes the files of the runs whose owner is gone
//!   and whose nodes are all dead ([`sweep`]); `coordinator clean [--dry-run]` does the
//!   same on demand. A run with a live node, or a live owner, is never touched. A run
//!   whose id carries no stamp (`--run-id NAME`) is removed only when none of its nodes
//!   is alive and its newest file is older than [`UNOWNED_MIN_AGE`] (a run that is just
//!   starting has files before it has nodes).
//! * One lock file ([`SWEEP_LOCK`], in iceoryx2's root directory) orders every removal
//!   on the host, so two processes never remove the same run's files at once, and a new
//!   run under a given id removes a dead one's leftovers before it opens.

use crate::config::{self, IpcOptions};
use crate::files;
use crate::nodes::{self, NodeLiveness};
use iceoryx2::prelude::SignalHandlingMode;
use shared::transport::{SwarmLayout, TransportError};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant, SystemTime};

pub use shared::transport::stamp::ProcessStamp;

/// A run whose id carries no owner stamp and none of whose nodes is alive is stale once
/// its newest file is this old.
pub const UNOWNED_MIN_AGE: Duration = Duration::from_secs(60);

/// The lock file (in iceoryx2's root directory) held while a run's files are removed.
pub const SWEEP_LOCK: &str = "srmr-sweep.lock";

/// How long a removal waits for [`SWEEP_LOCK`] before it goes ahead without it.
const LOCK_PATIENCE: Duration = Duration::from_secs(5);

/// The iceoryx2 options of the processes the coordinator starts (world-server, agents):
/// iceoryx2 catches SIGTERM (their parent-death signal) and SIGINT, and a blocked
/// `recv` returns [`TransportError::TerminationRequested`] within 100 ms, so they leave
/// through their normal exit path: endpoint closed (its node removed), then
/// [`last_one_out`].
pub fn child_ipc_options() -> IpcOptions {
    IpcOptions {
        signal_handling: SignalHandlingMode::HandleTerminationRequests,
        ..IpcOptions::default()
    }
}

/// The iceoryx2 options of an agent the coordinator starts: iceoryx2 installs no signal
/// handler, so a blocked `recv` sleeps in the kernel for its whole timeout (with
/// [`child_ipc_options`] it wakes every 100 ms to look at the termination flag: ten
/// wake-ups a second per agent). The agent needs no clean exit on a signal: the kernel
/// ends it with SIGKILL when the coordinator dies (its parent-death signal), SIGTERM keeps
/// its default action, and the run's files are removed by the coordinator, or by the
/// world-server when the coordinator is gone ([`leave_orphaned`]).
pub fn agent_ipc_options() -> IpcOptions {
    IpcOptions::default()
}

/// How long [`leave_orphaned`] waits, at most, for the run's other processes to be gone.
pub const ORPHAN_LEAVE_PATIENCE: Duration = Duration::from_secs(3);

/// Called by a process of run `run_id` the coordinator started, after it closed its
/// endpoint. While its parent (the coordinator, `supervised`) lives, nothing: the
/// coordinator removes the run's files once every process is gone, in one pass (a
/// thousand agents each looking for live nodes as they leave cost N² on the way out).
/// Otherwise ([`last_one_out`]) it removes the run's files if no process of the run is
/// alive any more, looking again for up to `patience` while some still are: the
/// world-server, told by its parent-death signal that the coordinator died, waits so for
/// the agents the kernel is killing at the same moment.
pub fn leave_orphaned(run_id: &str, parent: &shared::guard::ParentWatch, patience: Duration) {
    if parent.is_supervised() && !parent.gone() {
        return;
    }
    let t0 = Instant::now();
    loop {
        match last_one_out(run_id) {
            Ok(Some(_)) => return,
            Ok(None) if t0.elapsed() < patience => std::thread::sleep(Duration::from_millis(50)),
            Ok(None) => return,
            Err(e) => {
                tracing::warn!(run = run_id, error = %e, "could not remove the run's files");
                return;
            }
        }
    }
}

/// Holds [`SWEEP_LOCK`] (an `flock`) while alive; `None` inside when it could not be
/// had in time (the removal goes ahead: every step of it tolerates a racing one).
struct SweepLock(#[allow(dead_code)] Option<std::fs::File>);

fn sweep_lock() -> SweepLock {
    let dir = match config::prefix_config("rl-x_", &IpcOptions::default()) {
        Ok(c) => PathBuf::from(c.global.root_path().to_string()),
        Err(_) => return SweepLock(None),
    };
    let _ = std::fs::create_dir_all(&dir);
    let path = dir.join(SWEEP_LOCK);
    let file = match std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .create(true)
        .truncate(false)
        .open(&path)
    {
        Ok(f) => f,
        Err(e) => {
            tracing::debug!(path = %path.display(), error = %e, "no sweep lock");
            return SweepLock(None);
        }
    };
    let t0 = Instant::now();
    loop {
        if rustix::fs::flock(&file, rustix::fs::FlockOperation::NonBlockingLockExclusive).is_ok() {
            return SweepLock(Some(file));
        }
        if t0.elapsed() > LOCK_PATIENCE {
            tracing::warn!(path = %path.display(), "sweep lock busy; removing without it");
            return SweepLock(None);
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// Removes every file of run `run_id` if none of its nodes is alive (dead nodes
/// included); returns how many paths it deleted, or [`TransportError::RunActive`].
pub fn remove_if_unused(run_id: &str) -> Result<usize, TransportError> {
    let _lock = sweep_lock();
    files::remove_run_resources(&SwarmLayout::new(run_id, 1, 1))
}

/// Whether any node of the run whose files begin with `prefix` is alive (stops at the
/// first one found).
fn any_node_alive(prefix: &str) -> Result<bool, TransportError> {
    let config = config::prefix_config(prefix, &IpcOptions::default())?;
    nodes::any_alive_node::<crate::service::Ipc>(&config, |_| true)
}

/// Called by a process of run `run_id` after it closed its endpoint: if it was the
/// last one alive, removes the run's files. Returns the number removed (`None`: others
/// are still alive and the last of them will do it).
///
/// Every process closes its endpoint (its node disappears) before it looks, so the one
/// that closed last sees no live node and removes the files. The look needs no lock
/// (when 71 processes leave at once, most of them stop at the first live node they
/// find); only the removal takes [`SWEEP_LOCK`], and looks again under it.
pub fn last_one_out(run_id: &str) -> Result<Option<usize>, TransportError> {
    if any_node_alive(&config::run_prefix(run_id))? {
        return Ok(None);
    }
    match remove_if_unused(run_id) {
        Ok(n) => {
            if n > 0 {
                tracing::info!(run = run_id, removed = n, "last one out: run files removed");
            }
            Ok(Some(n))
        }
        Err(TransportError::RunActive { .. }) => Ok(None),
        Err(e) => Err(e),
    }
}

/// [`last_one_out`] for a process on its way out: a failure is logged, not returned.
pub fn leave(run_id: &str) {
    if let Err(e) = last_one_out(run_id) {
        tracing::warn!(run = run_id, error = %e, "could not remove the run's files");
    }
}

/// The files of one run found on disk.
#[derive(Clone, Debug)]
pub struct RunFiles {
    /// `rl-<id>_` (see [`run_prefix`](crate::run_prefix)).
    pub prefix: String,
    pub files: Vec<PathBuf>,
    /// The newest modification time among them.
    pub newest: Option<SystemTime>,
}

/// Every run that has files below iceoryx2's directories (`/dev/shm`, its root), by
/// prefix.
pub fn runs_on_disk() -> Result<Vec<RunFiles>, TransportError> {
    let mut runs: BTreeMap<String, RunFiles> = BTreeMap::new();
    for dir in files::resource_dirs(&SwarmLayout::new("x", 1, 1))? {
        collect_runs(&dir, &mut runs);
    }
    Ok(runs.into_values().collect())
}

fn collect_runs(dir: &Path, runs: &mut BTreeMap<String, RunFiles>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for entry in entries.flatten() {
        let name = entry.file_name();
        let name = name.to_string_lossy();
        let prefix = name
            .strip_prefix("rl-")
            .and_then(|rest| rest.find('_'))
            .map(|i| name[..i + 4].to_string());
        match prefix {
            Some(prefix) => {
                let modified = entry.metadata().and_then(|m| m.modified()).ok();
                let run = runs.entry(prefix.clone()).or_insert(RunFiles {
                    prefix,
                    files: Vec::new(),
                    newest: None,
                });
                run.files.push(entry.path());
                run.newest = run.newest.max(modified);
            }
            None if entry.file_type().is_ok_and(|t| t.is_dir()) => {
                collect_runs(&entry.path(), runs);
            }
            None => {}
        }
    }
}

/// Whether a run's files may go, and why.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Verdict {
    /// In use (or maybe in use): never touched.
    Live(String),
    /// Nobody will use these files again.
    Stale(String),
}

/// Judges `run` (see the module docs): a live node or a live owner keeps it.
pub fn judge(run: &RunFiles, now: SystemTime) -> Result<Verdict, TransportError> {
    let nodes = nodes::list_prefix_nodes(&run.prefix)?;
    let alive: Vec<&str> = nodes
        .iter()
        .filter(|n| n.state == NodeLiveness::Alive)
        .map(|n| n.name.as_str())
        .collect();
    if !alive.is_empty() {
        return Ok(Verdict::Live(format!(
            "{} live process(es): {}",
            alive.len(),
            alive.join(" ")
        )));
    }
    let dead = nodes
        .iter()
        .filter(|n| n.state != NodeLiveness::Alive)
        .count();
    Ok(match ProcessStamp::of_prefix(&run.prefix) {
        Some(owner) if owner.is_alive() => {
            Verdict::Live(format!("its owner (pid {}) is alive", owner.pid))
        }
        Some(owner) => Verdict::Stale(format!(
            "its owner (pid {}) is gone, {dead} dead node(s), none alive",
            owner.pid
        )),
        None => {
            let age = run
                .newest
                .and_then(|t| now.duration_since(t).ok())
                .unwrap_or_default();
            if age < UNOWNED_MIN_AGE {
                Verdict::Live(format!(
                    "no owner in its id and its newest file is {} s old (under {} s)",
                    age.as_secs(),
                    UNOWNED_MIN_AGE.as_secs()
                ))
            } else {
                Verdict::Stale(format!(
                    "no owner in its id, {dead} dead node(s), none alive, untouched for {} s",
                    age.as_secs()
                ))
            }
        }
    })
}

/// What [`sweep`] did (or, dry, would do) with one run.
#[derive(Clone, Debug)]
pub struct Swept {
    pub prefix: String,
    /// Files and directories of the run found.
    pub files: usize,
    pub verdict: Verdict,
    /// Files and directories of the run gone after the removal (0 on a dry run or for a
    /// live run).
    pub removed: usize,
    /// Why the removal failed, if it did.
    pub error: Option<String>,
}

/// Removes the files of every stale run on the host (see [`judge`]); with `dry_run`,
/// only says what it would remove. Every run found is in the answer, live ones too.
pub fn sweep(dry_run: bool) -> Result<Vec<Swept>, TransportError> {
    let _lock = if dry_run { None } else { Some(sweep_lock()) };
    let now = SystemTime::now();
    let mut out = Vec::new();
    for run in runs_on_disk()? {
        let verdict = judge(&run, now)?;
        let mut swept = Swept {
            prefix: run.prefix.clone(),
            files: run.files.len(),
            verdict,
            removed: 0,
            error: None,
        };
        if !dry_run && matches!(swept.verdict, Verdict::Stale(_)) {
            // iceoryx2's dead-node clean-up deletes most of the files itself: count what
            // is gone, not what the last step deleted.
            match files::remove_prefix_resources(&run.prefix) {
                Ok(_) => {
                    let left = files::prefix_resources(&run.prefix).map_or(0, |v| v.len());
                    swept.removed = run.files.len().saturating_sub(left);
                }
                Err(e) => swept.error = Some(e.to_string()),
            }
        }
        out.push(swept);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::run_prefix;
    use crate::endpoint::IpcTransport;
    use shared::transport::{unique_run_id, Peer};

    #[test]
    fn stamps_round_trip_and_survive_into_prefixes() {
        let me = ProcessStamp::me();
        assert!(me.start > 0, "no start time in /proc/self/stat");
        assert!(me.is_alive());
        assert_eq!(ProcessStamp::decode(&me.encode()), Some(me));
        let id = unique_run_id("a-tag_that is/long enough to be hashed");
        assert_eq!(ProcessStamp::of_run_id(&id), Some(me));
        assert_eq!(ProcessStamp::of_prefix(&run_prefix(&id)), Some(me));
        let worst = ProcessStamp {
            pid: 0x3f_ffff,
            start: 0xf_ffff_ffff,
        };
        let long = format!("{}-{}", worst.encode(), "y".repeat(40));
        assert_eq!(ProcessStamp::of_prefix(&run_prefix(&long)), Some(worst));
        for not in [
            "swarm-12-3",
            "p1",
            "1p",
            "xyzp1",
            "1pxyz",
            "pingpong",
            "rl-",
        ] {
            assert_eq!(ProcessStamp::of_run_id(not), None, "{not}");
        }
        assert_eq!(ProcessStamp::of_prefix("rl-probe1_"), None);
    }

    #[test]
    fn a_reused_pid_or_a_zombie_is_not_the_owner() {
        let me = ProcessStamp::me();
        let later = ProcessStamp {
            start: me.start + 1,
            ..me
        };
        assert!(!later.is_alive());
        let mut child = std::process::Command::new("true").spawn().expect("true");
        let pid = child.id();
        let stamp = ProcessStamp::of(pid);
        // Not reaped yet: a zombie once it has exited.
        let t0 = Instant::now();
        while stamp.is_some_and(|s| s.is_alive()) && t0.elapsed() < Duration::from_secs(10) {
            std::thread::sleep(Duration::from_millis(5));
        }
        assert!(!stamp.is_some_and(|s| s.is_alive()));
        child.wait().expect("wait");
        assert!(!ProcessStamp {
            pid: u32::MAX - 1,
            start: 1
        }
        .is_alive());
    }

    #[test]
    fn a_live_run_is_judged_live_and_a_sweep_leaves_it_alone() {
        let l = SwarmLayout::new(unique_run_id("sweep-live"), 1, 256);
        let prefix = run_prefix(&l.run_id);
        let t = IpcTransport::<crate::service::Ipc>::open(&l, Peer::World, &IpcOptions::default())
            .expect("open");
        let before = files::run_resources(&l).expect("list").len();
        assert!(before > 0);
        let swept = sweep(false).expect("sweep");
        let mine = swept
            .iter()
            .find(|s| s.prefix == prefix)
            .expect("the live run is found");
        assert!(matches!(mine.verdict, Verdict::Live(_)), "{mine:?}");
        assert_eq!(mine.removed, 0);
        assert_eq!(files::run_resources(&l).expect("list").len(), before);
        // Closed, the run's owner (this process) is still alive: still kept.
        drop(t);
        let run = runs_on_disk()
            .expect("runs")
            .into_iter()
            .find(|r| r.prefix == prefix)
            .expect("global_mgmt stays after a clean close");
        assert!(matches!(
            judge(&run, SystemTime::now()).expect("judge"),
            Verdict::Live(_)
        ));
        assert!(last_one_out(&l.run_id).expect("last one out").is_some());
        assert!(files::run_resources(&l).expect("list").is_empty());
    }

    #[test]
    fn a_run_of_a_dead_owner_is_stale_and_swept() {
        // A run id stamped with a process that is gone.
        let mut child = std::process::Command::new("true").spawn().expect("true");
        let gone = ProcessStamp::of(child.id()).unwrap_or(ProcessStamp {
            pid: child.id(),
            start: 1,
        });
        child.wait().expect("wait");
        let id = format!("{}-sweep-dead-{}", gone.encode(), std::process::id());
        let l = SwarmLayout::new(id, 1, 256);
        let prefix = run_prefix(&l.run_id);
        drop(
            IpcTransport::<crate::service::Ipc>::open(&l, Peer::World, &IpcOptions::default())
                .expect("open"),
        );
        let run = runs_on_disk()
            .expect("runs")
            .into_iter()
            .find(|r| r.prefix == prefix)
            .expect("found");
        let v = judge(&run, SystemTime::now()).expect("judge");
        assert!(matches!(v, Verdict::Stale(_)), "{v:?}");
        let dry = sweep(true).expect("dry");
        let mine = dry.iter().find(|s| s.prefix == prefix).expect("listed");
        assert_eq!(mine.removed, 0);
        assert!(!files::run_resources(&l).expect("list").is_empty());
        let swept = sweep(false).expect("sweep");
        let mine = swept.iter().find(|s| s.prefix == prefix).expect("listed");
        assert!(mine.removed > 0, "{mine:?}");
        assert!(files::run_resources(&l).expect("list").is_empty());
    }

    #[test]
    fn an_unowned_run_waits_for_its_files_to_age() {
        let run = RunFiles {
            prefix: run_prefix("no-owner-here"),
            files: Vec::new(),
            newest: Some(SystemTime::now()),
        };
        let now = SystemTime::now();
        assert!(matches!(judge(&run, now).expect("judge"), Verdict::Live(_)));
        let later = now + UNOWNED_MIN_AGE + Duration::from_secs(1);
        assert!(matches!(
            judge(&run, later).expect("judge"),
            Verdict::Stale(_)
        ));
    }
}
