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
