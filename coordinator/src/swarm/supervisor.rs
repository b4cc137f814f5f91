//! Starting and watching the swarm's processes (tokio): one task per child reports its
//! exit, one task reports Ctrl-C / SIGTERM; the driver thread hears both through a channel.

use anyhow::{Context, Result};
use rustix::fd::BorrowedFd;
use rustix::io::{fcntl_getfd, fcntl_setfd, FdFlags};
use shared::cpus::CpuSet;
use shared::transport::Peer;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc};
use std::time::Duration;

/// How long [`Supervisor::finish`] lets an agent close its endpoint before it kills it.
pub const AGENT_GRACE: Duration = Duration::from_secs(1);

/// Something the driver must hear about.
#[derive(Debug)]
pub enum Event {
    /// A child process ended (status text for the report).
    Exited {
        who: Peer,
        pid: u32,
        status: String,
        success: bool,
    },
    /// The user asked us to stop (SIGINT or SIGTERM).
    Interrupted,
}

/// The swarm's child processes, run by a tokio runtime of their own.
pub struct Supervisor {
    rt: tokio::runtime::Runtime,
    pids: HashMap<Peer, u32>,
    events_tx: mpsc::Sender<Event>,
    pub events: mpsc::Receiver<Event>,
    done: HashMap<Peer, tokio::sync::oneshot::Receiver<()>>,
    /// Set with [`Event::Interrupted`]: a loop that must not take the events (the
    /// start-up's spawns) can look at it.
    interrupted: Arc<AtomicBool>,
}

/// Where the workspace's binaries are: `SRMR_BIN_DIR`, or beside the running coordinator.
pub fn bin_dir() -> Result<PathBuf> {
    if let Some(d) = std::env::var_os("SRMR_BIN_DIR") {
        return Ok(PathBuf::from(d));
    }
    let exe = std::env::current_exe().context("locating the coordinator binary")?;
    Ok(exe.parent().map(Path::to_path_buf).unwrap_or_default())
}

impl Supervisor {
    pub fn new() -> Result<Supervisor> {
        let rt = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .enable_all()
            .thread_name("supervisor")
            .build()
            .context("starting the supervisor runtime")?;
        let (events_tx, events) = mpsc::channel();
        let tx = events_tx.clone();
        let interrupted = Arc::new(AtomicBool::new(false));
        let flag = interrupted.clone();
        rt.spawn(async move {
            let mut term =
                match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
                    Ok(s) => s,
                    Err(e) => {
                        tracing::warn!(error = %e, "cannot watch SIGTERM");
                        return;
                    }
                };
            // Every signal is news: a second one makes the run stop at once.
            loop {
                tokio::select! {
                    _ = tokio::signal::ctrl_c() => {}
                    _ = term.recv() => {}
                }
                flag.store(true, Ordering::SeqCst);
                if tx.send(Event::Interrupted).is_err() {
                    return;
                }
            }
        });
        Ok(Supervisor {
            rt,
            pids: HashMap::new(),
            events_tx,
            events,
            done: HashMap::new(),
            interrupted,
        })
    }

    /// Whether the user asked us to stop (SIGINT or SIGTERM) at some point.
    pub fn interrupt_requested(&self) -> bool {
        self.interrupted.load(Ordering::SeqCst)
    }

    /// Starts `program args` as peer `who`, in its own process group (so a Ctrl-C in the
    /// terminal reaches only the coordinator, which then stops everyone in order), with
    /// stderr going to `log`, and a parent-death signal (see [`super::orphans`]).
    /// With `cores`, the child may run on those cores only (set between fork and exec:
    /// it holds from the child's first instruction).
    pub fn spawn(
        &mut self,
        who: Peer,
        program: &Path,
        args: &[String],
        log: &Path,
        cores: Option<&CpuSet>,
    ) -> Result<u32> {
        let log_file =
            std::fs::File::create(log).with_context(|| format!("creating {}", log.display()))?;
        let _guard = self.rt.enter();
        let mut cmd = tokio::process::Command::new(program);
        cmd.args(args)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::from(log_file))
            .process_group(0)
            .kill_on_drop(true);
        let parent = std::process::id();
        // The child knows it is supervised (it then watches nothing but its parent id:
        // shared::guard) when its parent is the pid this names; it asks the kernel for its
        // parent-death signal itself (`shared::guard::die_with_supervisor`, see
        // super::orphans).
        cmd.env(shared::guard::SUPERVISOR_ENV, parent.to_string());
        // The cores: inherited when the coordinator runs on them already (it pins itself
        // to a placement that restricts, at the start-up's end: `Nodes::place`); only
        // otherwise a hook between fork and exec sets them, and the spawn is a fork (see
        // shared::guard::die_with_supervisor: without a hook the standard library spawns
        // with posix_spawn, copying nothing).
        let inherited = cores.is_none_or(|c| CpuSet::of_this_thread().is_ok_and(|mine| &mine == c));
        if !inherited {
            // Built before the fork: applying it allocates nothing.
            let affinity = cores.map(CpuSet::affinity);
            // SAFETY: the closure makes async-signal-safe system calls only.
            unsafe {
                cmd.pre_exec(move || match &affinity {
                    Some(a) => a.apply(0),
                    None => Ok(()),
                });
            }
        }
        no_inheritance();
        let mut child = cmd
            .spawn()
            .with_context(|| format!("starting {} ({})", who, program.display()))?;
        // A child that has no id any more has been reaped already: there is no process to
        // watch or signal (and a pid of 0 would signal our own process group).
        let pid = child.id().with_context(|| {
            format!(
                "{who} ({}) ended before it could be watched",
                program.display()
            )
        })?;
        self.pids.insert(who, pid);
        let tx = self.events_tx.clone();
        let (done_tx, done_rx) = tokio::sync::oneshot::channel();
        self.done.insert(who, done_rx);
        self.rt.spawn(async move {
            let (status, success) = match child.wait().await {
                Ok(s) => (s.to_string(), s.success()),
                Err(e) => (format!("wait failed: {e}"), false),
            };
            let _ = tx.send(Event::Exited {
                who,
                pid,
                status,
                success,
            });
            let _ = done_tx.send(());
        });
        Ok(pid)
    }

    pub fn pid(&self, who: Peer) -> Option<u32> {
        self.pids.get(&who).copied()
    }

    /// What peer `who`'s process is doing, as the kernel tells (for a stuck run's
    /// report): its state and the kernel function it waits in, e.g.
    /// `pid 123 S (sleeping) in do_epoll_wait`.
    pub fn describe(&self, who: Peer) -> String {
        let Some(pid) = self.pid(who) else {
            return "not started".into();
        };
        let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
        // The state is the field after the parenthesised command name.
        let state = stat
            .rsplit_once(')')
            .and_then(|(_, rest)| rest.split_whitespace().next())
            .unwrap_or("?");
        let name = match state {
            "R" => "running",
            "S" => "sleeping",
            "D" => "in uninterruptible wait",
            "T" | "t" => "stopped",
            "Z" => "zombie",
            _ => "gone or unknown",
        };
        let wchan = std::fs::read_to_string(format!("/proc/{pid}/wchan")).unwrap_or_default();
        let wchan = if wchan.is_empty() || wchan == "0" {
            String::new()
        } else {
            format!(" in {wchan}")
        };
        format!("pid {pid} {state} ({name}){wchan}")
    }

    /// Sends `sig` to peer `who`'s process (for tests and fault injection).
    pub fn signal(&self, who: Peer, sig: i32) {
        if let Some(pid) = self.pid(who) {
            signal_pid(pid, sig);
        }
    }

    /// Waits up to `grace` for every child to exit on its own (an agent: at most
    /// [`AGENT_GRACE`]), then kills the rest, all at once, and waits (2 s at most) for the
    /// kernel to end them.
    ///
    /// An agent told to shut down has nothing left to do (its policy was saved before, the
    /// run's files are the coordinator's to remove), and a thousand agents closing their
    /// endpoints one after the other on one core took seconds (6.4 s from SIGTERM to the
    /// last process at 700 agents): those not gone within [`AGENT_GRACE`] are killed,
    /// which the kernel does for all of them at once.
    pub fn finish(mut self, grace: Duration) {
        let done = std::mem::take(&mut self.done);
        let pids = self.pids.clone();
        self.rt.block_on(async move {
            let start = tokio::time::Instant::now();
            let mut late = Vec::new();
            // Agents first (their short grace), then the others (the world-server).
            let (agents, others): (Vec<_>, Vec<_>) = done
                .into_iter()
                .partition(|(w, _)| matches!(w, Peer::Agent(_)));
            for (who, mut rx) in agents {
                if tokio::time::timeout_at(start + grace.min(AGENT_GRACE), &mut rx)
                    .await
                    .is_err()
                {
                    late.push((who, rx));
                }
            }
            if !late.is_empty() {
                tracing::debug!(count = late.len(), "agents still closing; killing them");
                for (who, _) in &late {
                    if let Some(&pid) = pids.get(who) {
                        signal_pid(pid, 9);
                    }
                }
            }
            for (who, mut rx) in others {
                if tokio::time::timeout_at(start + grace, &mut rx)
                    .await
                    .is_err()
                {
                    late.push((who, rx));
                }
            }
            let names: Vec<String> = late
                .iter()
                .filter(|(w, _)| !matches!(w, Peer::Agent(_)))
                .map(|(w, _)| w.to_string())
                .collect();
            // (With no grace, the caller wants them killed: no news.)
            if !names.is_empty() && !grace.is_zero() {
                tracing::warn!(who = names.join(" "), "did not exit in time; killing it");
            }
            for (who, _) in &late {
                if let Some(&pid) = pids.get(who) {
                    signal_pid(pid, 9);
                }
            }
            let deadline = tokio::time::Instant::now() + Duration::from_secs(2);
            for (_, mut rx) in late {
                let _ = tokio::time::timeout_at(deadline, &mut rx).await;
            }
        });
        self.rt.shutdown_timeout(Duration::from_secs(2));
    }
}

/// Marks every descriptor of this process above stderr close-on-exec, so that a child
/// inherits none. iceoryx2 opens its files without `O_CLOEXEC`: before this, every agent
/// inherited the coordinator's descriptors of every service and port of the run (675 at
/// 100 agents, about 3 per agent of the run), which grew each spawn, and each agent's
/// share of the machine's files, with N. The child's own stdin, stdout and stderr are
/// duplicated onto 0-2 by the spawn, which clears the flag on them.
fn no_inheritance() {
    #[cfg(target_os = "linux")]
    {
        // SAFETY: close_range with CLOSE_RANGE_CLOEXEC only sets a flag on descriptors;
        // it closes nothing and touches no memory.
        let r = unsafe {
            libc::syscall(
                libc::SYS_close_range,
                3u32,
                u32::MAX,
                libc::CLOSE_RANGE_CLOEXEC,
            )
        };
        if r == 0 {
            return;
        }
    }
    // Older kernels: one look at every open descriptor.
    let Ok(dir) = std::fs::read_dir("/proc/self/fd") else {
        return;
    };
    let fds: Vec<i32> = dir
        .flatten()
        .filter_map(|e| e.file_name().to_str().and_then(|s| s.parse().ok()))
        .filter(|&fd| fd > 2)
        .collect();
    for fd in fds {
        // SAFETY: the number is only borrowed for F_GETFD/F_SETFD, which change nothing but
        // the flag; one closed since the listing (the listing's own) fails harmlessly.
        let fd = unsafe { BorrowedFd::borrow_raw(fd) };
        if let Ok(flags) = fcntl_getfd(fd) {
            let _ = fcntl_setfd(fd, flags | FdFlags::CLOEXEC);
        }
    }
}

/// Sends `sig` to the one process `pid` (0: only asks whether it is there); refuses
/// (`false`) a pid that would address a process group or every process (0, or one past
/// `i32::MAX` that turns negative), and a signal number that names no signal.
pub fn signal_pid(pid: u32, sig: i32) -> bool {
    use rustix::process::{kill_process, test_kill_process, Pid, Signal};
    let Some(p) = i32::try_from(pid)
        .ok()
        .filter(|&p| p > 0)
        .and_then(Pid::from_raw)
    else {
        return false;
    };
    // Whether the process is still there is the caller's question (its exit status).
    if sig == 0 {
        let _ = test_kill_process(p);
    } else if let Some(sig) = Signal::from_named_raw(sig) {
        let _ = kill_process(p, sig);
    } else {
        return false;
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A pid of 0 (what `child.id().unwrap_or(0)` used to give a reaped child) or one that
    /// turns negative must never reach kill(2): 0 is our own process group, -1 everyone.
    #[test]
    fn group_and_broadcast_pids_are_never_signalled() {
        assert!(!signal_pid(0, 0));
        assert!(!signal_pid(u32::MAX, 0));
        assert!(!signal_pid(1 << 31, 0));
        // Signal 0 only checks that the process exists: ours does.
        assert!(signal_pid(std::process::id(), 0));
        // A number that names no signal is refused, not sent.
        assert!(!signal_pid(std::process::id(), 1000));
    }
}
