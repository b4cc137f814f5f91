//! The swarm's transport over iceoryx2 shared memory: the
//! [`Transport`](shared::transport::Transport) and
//! [`StateBroadcast`](shared::transport::StateBroadcast) of `shared` between the processes
//! of one host, one process per peer, and the removal of a run's files when its processes
//! are gone.
//!
//! Everything iceoryx2 lives in this crate: `shared` holds the transport's types, the
//! in-memory backend and the contract suite every backend passes; the Zenoh backend is
//! the crate `transport-zenoh`.
//!
//! | module | what it holds |
//! |--------|---------------|
//! | [`endpoint`] | [`IpcTransport`], one peer's endpoint: its node, inbox, outboxes, the `Transport` on top |
//! | `inbox`, `outbox` (private) | the receiving side (drain, order per sender) and the sending side (waits, the connection probe) of an endpoint |
//! | [`header`] | [`MsgHeader`] and the peer codes every message carries, the transport's own message flags, the bytes of a hot frame |
//! | [`limits`] | the run's services, their names and limits, the buffer-full policy |
//! | `open` (private) | opening nodes and services race-free |
//! | [`state`] | the world's state broadcast and its [`StateWatcher`]s |
//! | [`config`] | [`IpcOptions`] and the run's iceoryx2 config and prefix |
//! | [`nodes`] | which nodes of a run are alive, and the clean-up of dead ones |
//! | [`files`] | a run's files and their removal |
//! | [`service`] | iceoryx2's `ipc` service with the futex event of [`futex_event`] |
//! | [`sweep`] | the removal of runs whose processes are gone, and the orphan rules |
//!
//! Every public item is re-exported here (`transport_ipc::IpcTransport`, ...).

pub mod config;
pub mod endpoint;
pub mod files;
pub mod futex_event;
pub mod header;
mod inbox;
pub mod limits;
pub mod nodes;
mod open;
mod outbox;
pub mod service;
pub mod state;
pub mod sweep;

pub use config::{prefix_config, run_config, run_prefix, IpcOptions, IPC_ROOT};
pub use endpoint::{IpcTransport, IpcTransportThreadsafe};
pub use files::{
    prefix_resources, remove_prefix_resources, remove_run_resources, resource_dirs, run_resources,
};
pub use header::{
    decode_hot, encode_hot, HotSample, MsgHeader, FLAG_HOT, FLAG_PROBE, FLAG_PROBE_ACK, HOT_BYTES,
};
pub use limits::{
    inbox_service_names, inbox_shards, mail_service_name, shard_of, InboxLimits, EVENT_MSG,
    MAX_SHARDS, SHARD_SENDERS, STATE_MAX_WATCHERS, STATE_SERVICE, STATE_WAKE_SERVICE,
};
pub use nodes::{
    cleanup_dead_nodes, dead_nodes, list_nodes, list_prefix_nodes, CleanupReport, NodeInfo,
    NodeLiveness,
};
pub use state::StateWatcher;
