//! The files of a run, and their removal once its processes are gone.
//!
//! iceoryx2 0.10 keeps its files in two places, every name beginning with the
//! run prefix: `/dev/shm/<prefix>*` (POSIX shared memory: data segments,
//! dynamic service configs, connections, node monitors) and its root
//! directory, by default `/tmp/iceoryx2/`, here [`IPC_ROOT`](crate::IPC_ROOT) =
//! `/dev/shm/iceoryx2/` (static service configs `services/<prefix>*.service`,
//! node details and tags `nodes/<node id>/<prefix>*`). The events' futex
//! words live in POSIX shared memory too ([`crate::service`]; iceoryx2's own unix
//! datagram sockets, `<prefix>*.event` in the root directory, are not used).
//! When every endpoint of a run is dropped iceoryx2 removes all of them
//! except one persistent segment per prefix, the node-id counter
//! `/dev/shm/<prefix><hash>_node.<version>.global_mgmt`; [`remove_run_resources`]
//! deletes that and whatever a crashed run left.

use std::path::{Path, PathBuf};

use shared::transport::{SwarmLayout, TransportError};

use crate::config::{prefix_config, run_prefix, IpcOptions};
use crate::nodes::{list_prefix_nodes, NodeLiveness};

/// Directories where iceoryx2 keeps the files of a run: the POSIX
/// shared-memory directory `/dev/shm` and the config's root path (on Linux
/// [`IPC_ROOT`](crate::IPC_ROOT), itself below `/dev/shm`).
pub fn resource_dirs(layout: &SwarmLayout) -> Result<Vec<PathBuf>, TransportError> {
    prefix_resource_dirs(&run_prefix(&layout.run_id))
}

fn prefix_resource_dirs(prefix: &str) -> Result<Vec<PathBuf>, TransportError> {
    let config = prefix_config(prefix, &IpcOptions::default())?;
    let root = PathBuf::from(config.global.root_path().to_string());
    let shm = PathBuf::from("/dev/shm");
    Ok(if root.starts_with(&shm) {
        vec![shm]
    } else {
        vec![shm, root]
    })
}

/// Every file or directory (below [`resource_dirs`]) belonging to the run,
/// i.e. whose name starts with the run prefix.
pub fn run_resources(layout: &SwarmLayout) -> Result<Vec<PathBuf>, TransportError> {
    prefix_resources(&run_prefix(&layout.run_id))
}

/// Every file or directory (below [`resource_dirs`]) whose name starts with `prefix`.
pub fn prefix_resources(prefix: &str) -> Result<Vec<PathBuf>, TransportError> {
    let mut out = Vec::new();
    for dir in prefix_resource_dirs(prefix)? {
        collect_prefixed(&dir, prefix, &mut out)?;
    }
    Ok(out)
}

fn collect_prefixed(
    dir: &Path,
    prefix: &str,
    out: &mut Vec<PathBuf>,
) -> Result<(), TransportError> {
    let entries = match std::fs::read_dir(dir) {
        Ok(e) => e,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(source) => {
            return Err(TransportError::Io {
                path: dir.display().to_string(),
                source,
            })
        }
    };
    for entry in entries.flatten() {
        let path = entry.path();
        let matches = entry
            .file_name()
            .to_str()
            .is_some_and(|n| n.starts_with(prefix));
        if matches {
            out.push(path);
        } else if entry.file_type().is_ok_and(|t| t.is_dir()) {
            collect_prefixed(&path, prefix, out)?;
        }
    }
    Ok(())
}

/// After a run: deletes every file of the run that is still left in `/dev/shm`
/// and `/tmp/iceoryx2` (normally nothing: iceoryx2 removes everything when the
/// last endpoint is dropped; leftovers come from killed processes). Refuses
/// while a node of the run is alive. Returns the number of paths deleted.
///
/// With no node alive nobody maps these files any more, so they are simply
/// deleted: iceoryx2's own dead-node clean-up ([`cleanup_dead_nodes`](crate::cleanup_dead_nodes)) would
/// end the same way, but it first takes each dead node out of every service it
/// had opened, one service and one connection at a time; for a killed
/// coordinator of 70 agents (71 outboxes), with 4 busy loops beside the swarm,
/// the last process out spent seconds there (docs/RELIABILITY.md).
pub fn remove_run_resources(layout: &SwarmLayout) -> Result<usize, TransportError> {
    remove_prefix_resources(&run_prefix(&layout.run_id))
}

/// [`remove_run_resources`] of the run whose files begin with `prefix`.
pub fn remove_prefix_resources(prefix: &str) -> Result<usize, TransportError> {
    let alive: Vec<String> = list_prefix_nodes(prefix)?
        .into_iter()
        .filter(|n| n.state == NodeLiveness::Alive)
        .map(|n| n.name)
        .collect();
    if !alive.is_empty() {
        return Err(TransportError::RunActive { alive });
    }
    let node_dir = prefix_config(prefix, &IpcOptions::default())?
        .global
        .node_dir()
        .to_string();
    let node_dir = Path::new(&node_dir);
    let mut removed = 0;
    let mut last_parent: Option<PathBuf> = None;
    for path in prefix_resources(prefix)? {
        let r = if path.is_dir() {
            std::fs::remove_dir_all(&path)
        } else {
            std::fs::remove_file(&path)
        };
        match r {
            Ok(()) => removed += 1,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(source) => {
                return Err(TransportError::Io {
                    path: path.display().to_string(),
                    source,
                })
            }
        }
        // A node's files live in `nodes/<node id>/` (the directory itself is
        // not prefixed; they are listed together): drop the directory once the
        // listing moved past it (one attempt per directory, not per file).
        let parent = path.parent().map(Path::to_path_buf);
        if parent != last_parent {
            if let Some(done) = last_parent.take() {
                if done.parent() == Some(node_dir) {
                    let _ = std::fs::remove_dir(&done);
                }
            }
            last_parent = parent;
        }
    }
    if let Some(done) = last_parent {
        if done.parent() == Some(node_dir) {
            let _ = std::fs::remove_dir(&done);
        }
    }
    if removed > 0 {
        tracing::info!(prefix, removed, "removed leftover iceoryx2 files");
    }
    Ok(removed)
}
