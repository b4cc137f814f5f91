//! The swarm's processes do not outlive the coordinator: each gets a parent-death signal,
//! set between fork and exec (Linux `PR_SET_PDEATHSIG`).
//!
//! * An agent gets **SIGKILL**: it holds nothing the run needs once the coordinator is gone
//!   (the checkpoints are the coordinator's), so the kernel ends it at once, however many
//!   there are and however busy the machine is. (With SIGTERM each of a thousand agents
//!   had to be scheduled, close its endpoint and look for other live nodes: 34-42 s on one
//!   core, issue 23.)
//! * The world-server gets **SIGTERM**, which it catches
//!   (`shared::transport::sweep::child_ipc_options`): its blocked `recv` returns, it closes
//!   its endpoint, waits (a few seconds at most) for the agents' nodes to be gone and
//!   removes the run's files (`shared::transport::sweep::leave_orphaned`).
//!
//! Their parent-pid guard stays as the fallback (other systems, or a signal lost).
//!
//! Linux sends the signal when the *thread* that forked the child ends, not the process:
//! the driver starts every process of a run from the thread that runs it, which outlives
//! them (`Supervisor::finish` waits for them).

/// The signal the world-server gets when the coordinator dies.
pub const PARENT_DEATH_SIGNAL: i32 = libc::SIGTERM;

/// The signal an agent gets when the coordinator dies.
pub const AGENT_PARENT_DEATH_SIGNAL: i32 = libc::SIGKILL;

/// Runs in the child between fork and exec (async-signal-safe calls only, no
/// allocation): asks for `signal` when the parent dies, then checks that the parent
/// (`parent`, its pid taken before the fork) has not died already, in which case the
/// signal would never come and the child does not start.
pub fn die_with_parent(parent: u32, signal: i32) -> std::io::Result<()> {
    #[cfg(target_os = "linux")]
    {
        // SAFETY: prctl and getppid are async-signal-safe system calls; no memory is
        // touched.
        unsafe {
            if libc::prctl(
                libc::PR_SET_PDEATHSIG,
                signal as libc::c_ulong,
                0 as libc::c_ulong,
                0 as libc::c_ulong,
                0 as libc::c_ulong,
            ) != 0
            {
                return Err(std::io::Error::last_os_error());
            }
            if libc::getppid() as u32 != parent {
                return Err(std::io::Error::from_raw_os_error(libc::ESRCH));
            }
        }
    }
    #[cfg(not(target_os = "linux"))]
    let _ = (parent, signal);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::process::{CommandExt, ExitStatusExt};
    use std::time::{Duration, Instant};

    #[test]
    fn a_child_gets_the_signal_when_the_thread_that_started_it_ends() {
        // Linux ties the signal to the forking thread: a thread that starts a child and
        // ends stands in for a coordinator that dies.
        let child = std::thread::spawn(|| {
            let parent = std::process::id();
            let mut cmd = std::process::Command::new("sleep");
            cmd.arg("30");
            // SAFETY: die_with_parent makes async-signal-safe calls only.
            unsafe {
                cmd.pre_exec(move || die_with_parent(parent, PARENT_DEATH_SIGNAL));
            }
            cmd.spawn().expect("spawn sleep")
        })
        .join()
        .expect("thread");
        let mut child = child;
        let t0 = Instant::now();
        let status = loop {
            if let Some(s) = child.try_wait().expect("try_wait") {
                break s;
            }
            if t0.elapsed() > Duration::from_secs(20) {
                let _ = child.kill();
                panic!("the child outlived its parent thread by 20 s");
            }
            std::thread::sleep(Duration::from_millis(5));
        };
        assert_eq!(status.signal(), Some(PARENT_DEATH_SIGNAL));
    }

    #[test]
    fn a_child_whose_parent_is_already_gone_does_not_start() {
        let mut cmd = std::process::Command::new("true");
        // Not our pid: as if the parent had died between fork and prctl.
        let not_parent = std::process::id().wrapping_add(1);
        // SAFETY: as above.
        unsafe {
            cmd.pre_exec(move || die_with_parent(not_parent, PARENT_DEATH_SIGNAL));
        }
        let err = cmd.spawn().expect_err("refused");
        assert_eq!(err.raw_os_error(), Some(libc::ESRCH), "{err}");
    }
}
