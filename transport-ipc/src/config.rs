//! The endpoint's options and the run's iceoryx2 config: every resource of a run lives
//! under a prefix derived from its id ([`run_prefix`]), in iceoryx2's default settings
//! with the root [`IPC_ROOT`] ([`run_config`]).

use std::time::Duration;

use iceoryx2::config::Config;
use iceoryx2::prelude::*;
use shared::transport::{SwarmLayout, TransportError};

/// Options of the iceoryx2 backend. Must not influence service settings, so
/// processes may differ in them.
#[derive(Clone, Debug)]
pub struct IpcOptions {
    /// Signal handling of the endpoint's iceoryx2 node. Default `Disabled`:
    /// iceoryx2 installs no handler and SIGINT/SIGTERM keep their default or
    /// application (e.g. tokio) disposition; the coordinator handles signals
    /// itself. `HandleTerminationRequests`: iceoryx2's capture handlers for
    /// SIGINT/SIGTERM (and other non-fatal signals) are installed when the
    /// endpoint opens, the process is no longer terminated by them, and a
    /// blocked [`Transport::recv`](shared::transport::Transport::recv) returns
    /// [`TransportError::TerminationRequested`] instead (within 100 ms: in
    /// that mode recv waits in slices of at most 100 ms, since the signal may
    /// be delivered to another thread).
    pub signal_handling: SignalHandlingMode,
    /// Let iceoryx2 scan for and remove dead nodes whenever a node is created
    /// or destroyed and whenever a service is opened. Default `false`: many
    /// processes doing that at once raced in iceoryx2 (upstream issues 1578,
    /// 1880); the coordinator calls [`cleanup_dead_nodes`](crate::cleanup_dead_nodes) once instead.
    pub auto_cleanup_dead_nodes: bool,
    /// How long a send waits for room in a full inbox before failing with
    /// [`TransportError::ReceiverFull`].
    pub send_timeout: Duration,
    /// How long opening retries transient iceoryx2 failures (another process
    /// is creating or removing the same service right now).
    pub open_timeout: Duration,
    /// How long dropping an endpoint waits, at most, for peers that have not
    /// yet confirmed their connection (see [`IpcTransport::close`](crate::IpcTransport::close)). Without
    /// it, messages sent shortly before exiting to a peer that has not
    /// received since we opened are lost. 0 disables the wait.
    pub linger: Duration,
    /// Open the outbox to a peer at the first send to it (or the first question whether
    /// it is connected) rather than when the endpoint opens. Default `false`: every
    /// failure surfaces at open. The coordinator opens lazily: it spawns the agents after
    /// opening its endpoint, and every forked child copies, and closes at exec, the
    /// descriptors its parent holds: with an outbox to each of 1,000 agents' inboxes that
    /// was about 8,000 at every spawn (BENCHMARKS.md, "Scale").
    pub lazy_outboxes: bool,
}

impl Default for IpcOptions {
    fn default() -> Self {
        Self {
            signal_handling: SignalHandlingMode::Disabled,
            auto_cleanup_dead_nodes: false,
            send_timeout: Duration::from_secs(1),
            open_timeout: Duration::from_secs(5),
            linger: Duration::from_secs(1),
            lazy_outboxes: false,
        }
    }
}

/// Prefix of every iceoryx2 resource of the run `run_id`: `rl-<id>_`, where
/// `<id>` keeps `[A-Za-z0-9-]` and maps everything else to `-`; if that
/// changed something or `<id>` is longer than 24 characters it is cut to 16
/// and a 48-bit hash of the original is appended (at most 33 characters in
/// all: unix socket paths of iceoryx2 events must stay below 108 bytes).
/// Since `<id>` never contains `_`, no run's prefix is a prefix of another's.
pub fn run_prefix(run_id: &str) -> String {
    let mut id: String = run_id
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' {
                c
            } else {
                '-'
            }
        })
        .collect();
    if id != run_id || id.len() > 24 {
        id.truncate(16);
        id.push_str(&format!(
            "-{:012x}",
            fnv1a(run_id.as_bytes()) & 0xffff_ffff_ffff
        ));
    }
    format!("rl-{id}_")
}

fn fnv1a(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in bytes {
        h ^= u64::from(*b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// Where iceoryx2 keeps its non-shared-memory files (static service configs,
/// node monitors/details/tags, event sockets). iceoryx2's default is
/// `/tmp/iceoryx2/`, which on this host is a disk: every static file is
/// fsync'ed, and opening the endpoints of a 32-agent swarm took 3.8 s there
/// against 0.23 s on tmpfs. Identical for every process of the project.
#[cfg(target_os = "linux")]
pub const IPC_ROOT: &str = "/dev/shm/iceoryx2/";

/// The iceoryx2 config of a run: iceoryx2 defaults (deliberately *not* the
/// global config, which depends on config files and the working directory),
/// the root [`IPC_ROOT`], the run's prefix, and the dead-node cleanup switches.
pub fn run_config(layout: &SwarmLayout, options: &IpcOptions) -> Result<Config, TransportError> {
    prefix_config(&run_prefix(&layout.run_id), options)
}

/// [`run_config`] for the run whose files begin with `prefix` (see [`run_prefix`]): for a
/// sweep that finds runs by their files and does not know their ids.
pub fn prefix_config(prefix: &str, options: &IpcOptions) -> Result<Config, TransportError> {
    let mut config = Config::default();
    config.global.prefix = FileName::new(prefix.as_bytes())
        .map_err(|e| TransportError::InvalidLayout(format!("run prefix {prefix:?}: {e:?}")))?;
    #[cfg(target_os = "linux")]
    {
        let root = iceoryx2::prelude::Path::new(IPC_ROOT.as_bytes()).map_err(|e| {
            TransportError::InvalidLayout(format!("iceoryx2 root {IPC_ROOT:?}: {e:?}"))
        })?;
        config.global.set_root_path(&root);
    }
    let auto = options.auto_cleanup_dead_nodes;
    config.global.node.cleanup_dead_nodes_on_creation = auto;
    config.global.node.cleanup_dead_nodes_on_destruction = auto;
    config.global.service.cleanup_dead_nodes_on_open = auto;
    Ok(config)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn run_prefixes() {
        assert_eq!(run_prefix("abc-1"), "rl-abc-1_");
        let long = "x".repeat(300);
        for id in [
            long.as_str(),
            "a_b",
            "a/b c",
            "ünïcode",
            "swarm-24103-18f077388ae1791d-0",
        ] {
            let p = run_prefix(id);
            assert!(p.len() <= 33, "{p}");
            assert!(p.starts_with("rl-") && p.ends_with('_'));
            assert!(!p[..p.len() - 1].contains('_'), "{p}");
            assert!(FileName::new(p.as_bytes()).is_ok(), "{p}");
        }
        // different ids that sanitize alike still differ
        assert_ne!(run_prefix("a_b"), run_prefix("a-b"));
        assert_ne!(run_prefix("a_b"), run_prefix("a/b"));
    }
}
