//! The swarm's processes do not outlive the coordinator: each gets a parent-death signal
//! (Linux `PR_SET_PDEATHSIG`), which it asks for itself first thing in `main`
//! (`shared::guard::die_with_supervisor`: the coordinator then spawns with posix_spawn,
//! not fork).
//!
//! * An agent gets **SIGKILL**: it holds nothing the run needs once the coordinator is gone
//!   (the checkpoints are the coordinator's), so the kernel ends it at once, however many
//!   there are and however busy the machine is. (With SIGTERM each of a thousand agents
//!   had to be scheduled, close its endpoint and look for other live nodes: 34-42 s on one
//!   core, issue 23.)
//! * The world-server gets **SIGTERM**, which it catches
//!   (`transport_ipc::sweep::child_ipc_options`): its blocked `recv` returns, it closes
//!   its endpoint, waits (a few seconds at most) for the agents' nodes to be gone and
//!   removes the run's files (`transport_ipc::sweep::leave_orphaned`).
//!
//! Their parent-pid guard stays as the fallback (other systems, or a signal lost).
//!
//! Linux sends the signal when the *thread* that forked the child ends, not the process:
//! the driver starts every process of a run from the thread that runs it, which outlives
//! them (`Supervisor::finish` waits for them).

pub use shared::guard::{AGENT_PARENT_DEATH_SIGNAL, WORLD_PARENT_DEATH_SIGNAL};
