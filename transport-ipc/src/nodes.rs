//! Liveness of a run's iceoryx2 nodes (one per endpoint or watcher: which are alive,
//! which died without cleaning up) and the clean-up of dead ones.

use std::time::Duration;

use iceoryx2::config::Config;
use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;
use shared::transport::{SwarmLayout, TransportError};

use crate::config::{prefix_config, run_prefix, IpcOptions};
use crate::service;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum NodeLiveness {
    Alive,
    /// The process died without cleaning up; its resources are stale.
    Dead,
    /// Inaccessible or inconsistent (iceoryx2 could not tell).
    Unknown,
}

#[derive(Clone, Debug, PartialEq, Eq)]
pub struct NodeInfo {
    /// Node name (`world`, `coordinator`, `agent-3`, `watcher-…`), empty if
    /// its details could not be read.
    pub name: String,
    /// Process id, if known.
    pub pid: Option<i32>,
    pub state: NodeLiveness,
}

fn list_nodes_with<S: Service>(config: &Config) -> Result<Vec<NodeInfo>, TransportError> {
    let mut out = Vec::new();
    Node::<S>::list(config, |state| {
        let info = match &state {
            NodeState::Alive(v) => node_info(v.details(), NodeLiveness::Alive),
            NodeState::Dead(v) => node_info(v.details(), NodeLiveness::Dead),
            NodeState::Inaccessible(_) | NodeState::Undefined(_) => NodeInfo {
                name: String::new(),
                pid: None,
                state: NodeLiveness::Unknown,
            },
        };
        out.push(info);
        CallbackProgression::Continue
    })
    .map_err(|e| TransportError::Liveness {
        source: Box::new(e),
    })?;
    Ok(out)
}

/// Whether a live node of the config's run has details that `matches` (stops at
/// the first).
pub(crate) fn any_alive_node<S: Service>(
    config: &Config,
    mut matches: impl FnMut(Option<&iceoryx2::node::NodeDetails>) -> bool,
) -> Result<bool, TransportError> {
    let mut found = false;
    Node::<S>::list(config, |state| {
        if let NodeState::Alive(v) = &state {
            if matches(v.details().as_ref()) {
                found = true;
                return CallbackProgression::Stop;
            }
        }
        CallbackProgression::Continue
    })
    .map_err(|e| TransportError::Liveness {
        source: Box::new(e),
    })?;
    Ok(found)
}

fn node_info(details: &Option<iceoryx2::node::NodeDetails>, state: NodeLiveness) -> NodeInfo {
    match details {
        Some(d) => NodeInfo {
            name: d.name().as_str().to_string(),
            pid: Some(d.process_id().value()),
            state,
        },
        None => NodeInfo {
            name: String::new(),
            pid: None,
            state,
        },
    }
}

/// Every iceoryx2 node of the run (alive, dead or unknown).
pub fn list_nodes(layout: &SwarmLayout) -> Result<Vec<NodeInfo>, TransportError> {
    list_prefix_nodes(&run_prefix(&layout.run_id))
}

/// Every iceoryx2 node of the run whose files begin with `prefix`.
pub fn list_prefix_nodes(prefix: &str) -> Result<Vec<NodeInfo>, TransportError> {
    list_nodes_with::<service::Ipc>(&prefix_config(prefix, &IpcOptions::default())?)
}

/// The nodes of the run whose process died without cleaning up (e.g. a
/// killed agent: look for `agent-<i>`).
pub fn dead_nodes(layout: &SwarmLayout) -> Result<Vec<NodeInfo>, TransportError> {
    Ok(list_nodes(layout)?
        .into_iter()
        .filter(|n| n.state == NodeLiveness::Dead)
        .collect())
}

/// Result of [`cleanup_dead_nodes`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct CleanupReport {
    pub cleaned: usize,
    pub failed: usize,
}

/// Removes the stale resources of every dead node of the run (and removes the
/// dead nodes from the services they had opened). Call once, from one process
/// (the coordinator), e.g. before spawning or after a peer was killed.
pub fn cleanup_dead_nodes(layout: &SwarmLayout) -> Result<CleanupReport, TransportError> {
    cleanup_prefix_dead_nodes(&run_prefix(&layout.run_id))
}

/// [`cleanup_dead_nodes`] of the run whose files begin with `prefix`.
fn cleanup_prefix_dead_nodes(prefix: &str) -> Result<CleanupReport, TransportError> {
    let config = prefix_config(prefix, &IpcOptions::default())?;
    let mut dead = Vec::new();
    Node::<service::Ipc>::list(&config, |state| {
        if let NodeState::Dead(v) = state {
            dead.push(v);
        }
        CallbackProgression::Continue
    })
    .map_err(|e| TransportError::Liveness {
        source: Box::new(e),
    })?;
    let mut report = CleanupReport::default();
    for v in dead {
        let id = v.id().to_string();
        match v.blocking_remove_stale_resources(Duration::from_secs(1)) {
            Ok(()) => report.cleaned += 1,
            Err(e) => {
                tracing::warn!(node = %id, error = ?e, "dead node cleanup failed");
                report.failed += 1;
            }
        }
    }
    if report.cleaned + report.failed > 0 {
        tracing::info!(prefix, ?report, "cleaned up dead iceoryx2 nodes");
    }
    Ok(report)
}
