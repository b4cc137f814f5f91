//! How a node started by the coordinator tells that the coordinator is gone, besides the
//! transport's liveness (`Transport::peer_alive`), which costs more to ask.
//!
//! A node whose parent is the coordinator asks nothing else: the coordinator watches the
//! world-server (its exit is a child's exit) and stops or restarts the run's processes
//! when it dies, so a watched node never scans the transport for its peers. On iceoryx2
//! such a scan is `Node::list`, a walk over every node of the run (files opened, locks
//! tested, a TOML file parsed per node): a thousand waiting agents doing it every few
//! seconds cost the machine N² (docs/results/scale-diagnosis.txt). The coordinator's
//! death reaches a watched node from the kernel (its parent-death signal, set when the
//! coordinator spawns it: `coordinator/src/swarm/orphans.rs`), and from the parent id
//! as a fallback.

/// The environment variable the coordinator sets in every process it starts: its own pid.
/// A process whose parent has that pid is supervised (see the module docs).
pub const SUPERVISOR_ENV: &str = "SRMR_SUPERVISOR_PID";

/// The parent process a node watches. A process the coordinator started is its child:
/// when the coordinator dies the process is re-parented, which one system call tells. A
/// node on a thread of the coordinator, or one started by hand on another machine, has
/// no such parent to watch.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ParentWatch {
    parent: Option<u32>,
    /// The parent is the coordinator ([`SUPERVISOR_ENV`] names it): it supervises the
    /// world-server and this process, so nothing else needs watching.
    supervised: bool,
}

impl ParentWatch {
    /// Watches this process's parent; supervised if the parent is the coordinator that
    /// set [`SUPERVISOR_ENV`] when it started this process.
    pub fn this_process() -> ParentWatch {
        let parent = std::os::unix::process::parent_id();
        let supervised = std::env::var(SUPERVISOR_ENV)
            .ok()
            .and_then(|v| v.parse::<u32>().ok())
            == Some(parent);
        ParentWatch {
            parent: Some(parent),
            supervised,
        }
    }

    /// Watches nothing.
    pub fn none() -> ParentWatch {
        ParentWatch {
            parent: None,
            supervised: false,
        }
    }

    /// Whether the coordinator started this process and is its parent: the node then
    /// needs no other liveness of the coordinator or the world-server (module docs).
    pub fn is_supervised(&self) -> bool {
        self.supervised
    }

    /// Whether the watched parent is gone (this process was re-parented).
    pub fn gone(&self) -> bool {
        self.parent
            .is_some_and(|p| std::os::unix::process::parent_id() != p)
    }
}

/// The signal the world-server asks for when the coordinator dies: it catches it, closes
/// its endpoint and removes the run's files once the agents are gone.
#[cfg(target_os = "linux")]
pub const WORLD_PARENT_DEATH_SIGNAL: i32 = rustix::process::Signal::TERM.as_raw();
#[cfg(not(target_os = "linux"))]
pub const WORLD_PARENT_DEATH_SIGNAL: i32 = 15;

/// The signal an agent asks for when the coordinator dies: the kernel ends it at once.
#[cfg(target_os = "linux")]
pub const AGENT_PARENT_DEATH_SIGNAL: i32 = rustix::process::Signal::KILL.as_raw();
#[cfg(not(target_os = "linux"))]
pub const AGENT_PARENT_DEATH_SIGNAL: i32 = 9;

/// Asks the kernel for `signal` when the coordinator that started this process dies (Linux
/// `PR_SET_PDEATHSIG`), if [`SUPERVISOR_ENV`] says a coordinator started it; then checks
/// that the coordinator is still the parent (it may have died before the call, and the
/// signal would never come). Call it first thing in `main`.
///
/// The child sets it itself, after exec, rather than the coordinator between fork and exec:
/// a `pre_exec` hook makes the coordinator fork (copying its page tables, which grow with
/// every agent's shared memory it maps: most of a 1,000-agent start-up's time), where
/// without one it spawns with `posix_spawn` (`vfork`: nothing copied). The kernel ties the
/// signal to the thread that spawned the process; the coordinator's driver thread
/// outlives its children (`coordinator/src/swarm/orphans.rs`).
pub fn die_with_supervisor(signal: i32) -> std::io::Result<()> {
    let Some(pid) = std::env::var(SUPERVISOR_ENV)
        .ok()
        .and_then(|v| v.parse::<u32>().ok())
    else {
        return Ok(());
    };
    #[cfg(target_os = "linux")]
    {
        let signal = rustix::process::Signal::from_named_raw(signal).ok_or_else(|| {
            std::io::Error::new(
                std::io::ErrorKind::InvalidInput,
                format!("{signal} is not a signal"),
            )
        })?;
        rustix::process::set_parent_process_death_signal(Some(signal))?;
    }
    #[cfg(not(target_os = "linux"))]
    let _ = signal;
    if std::os::unix::process::parent_id() != pid {
        return Err(std::io::Error::new(
            std::io::ErrorKind::NotFound,
            format!("the coordinator that started this process (pid {pid}) is gone"),
        ));
    }
    Ok(())
}
