//! The swarm's transport over iceoryx2 shared memory: the
//! [`Transport`](shared::transport::Transport) and
//! [`StateBroadcast`](shared::transport::StateBroadcast) of `shared` between the processes
//! of one host (module [`ipc`], re-exported here), the iceoryx2 service it opens
//! ([`service`]: iceoryx2's `ipc` service with the futex event of [`futex_event`]), and the
//! removal of a run's files when its processes are gone ([`sweep`]).
//!
//! Everything iceoryx2 lives in this crate: `shared` holds the transport's types, the
//! in-memory backend and the contract suite every backend passes; the Zenoh backend is
//! the crate `transport-zenoh`.

pub mod futex_event;
pub mod ipc;
pub mod service;
pub mod sweep;

pub use ipc::*;
