//! The run's iceoryx2 services and their limits.
//!
//! # Services
//!
//! All services of a run live in their own iceoryx2 namespace: the config's
//! `global.prefix` is derived from [`SwarmLayout::run_id`] (see [`run_prefix`](crate::run_prefix)),
//! so two runs (or two parallel tests) never see each other. Every peer `P`
//! (`world`, `coordinator`, `agent-<i>`) owns an inbox made of two services:
//!
//! | service          | pattern                               | purpose                  |
//! |------------------|---------------------------------------|--------------------------|
//! | `swarm/P/inbox`  | pub-sub, `[u8]`, header `MsgHeader`   | hot frames ([`FLAG_HOT`](crate::FLAG_HOT), 32 bytes) and control messages (≤ max_ctrl_bytes) |
//! | `swarm/P/wake`   | event                                 | "you have mail"          |
//!
//! plus, for the world's broadcast, `swarm/state` (pub-sub `[u8]`) and
//! `swarm/state/wake` (event). A sender publishes the sample, then notifies the
//! receiver's wake service with [`EVENT_MSG`]; the receiver blocks on its listener
//! (no spinning), consumes the pending events and then drains its subscriber, as many
//! messages as they counted notifications (a wait that ends without an event, and
//! every `try_recv`, drains it fully).
//!
//! Hot frames and control messages share one service (they had one each until issue
//! 23): every service a process opens costs it descriptors for as long as it is open
//! (its static config, the node's tag of it, its dynamic config; per port a tag, per
//! publisher its data segment, per connection a file), and the world-server and the
//! coordinator open every agent's inbox and are subscribed by every agent: one
//! service fewer per inbox took the world-server from 26 to 16 descriptors per agent
//! (docs/results/scale-diagnosis.txt), which is what lets 1,000 agents fit a
//! 20,000-file limit.
//!
//! # Limits
//!
//! Limits are derived from the layout only (see [`InboxLimits`]) and every
//! process opens every service with `open_or_create` and the *same explicit*
//! settings. (Opening an existing service treats the settings as minimums and
//! the creator's values win; since all values are identical, whoever creates
//! first makes no difference.) With `s` = number of senders to the inbox
//! (`agents + 1` for world and coordinator, `2` for an agent):
//! buffer `(s + 16) + (2s + 16)` (at most 32 + 64: the hot and control buffers of
//! [`shared::transport`]) per connection (one sender's queue), history 0, publishers `s + 2`,
//! subscribers 2 (owner + one spare for a restarted owner), nodes `s + 4`,
//! notifiers `s + 2`, listeners 2.
//!
//! # Buffer-full policy
//!
//! Safe overflow is **disabled** on inbox services: nothing is ever overwritten.
//! A sender that finds the receiver's buffer full waits (iceoryx2 backpressure
//! with an adaptive yield/sleep wait) for up to [`IpcOptions::send_timeout`](crate::IpcOptions::send_timeout); if
//! there is still no room the message is not delivered and the send fails with
//! [`TransportError::ReceiverFull`](shared::transport::TransportError::ReceiverFull). The state broadcast is the opposite: safe
//! overflow enabled, observers lose the oldest states, the world never waits.

use shared::transport::{ctrl_buffer_size, hot_buffer_size, Peer, SwarmLayout};

/// Event id of a notification that names no subscriber (a sender's retry while the
/// receiver has not connected yet): the receiver drains its subscriber fully.
pub(crate) const EVENT_MAIL: usize = 1;
/// Event id a sender notifies after a message (hot or control): the receiver takes one
/// more message from its subscriber.
pub const EVENT_MSG: usize = 2;
/// Greatest event id used (services are created with this maximum). Keep it
/// small: every listener wake-up scans all ids; iceoryx2's default of 255
/// cost ~5 us per ping-pong round trip.
pub(crate) const EVENT_ID_MAX: usize = 7;
/// Spare publisher/notifier slots per inbox (restarted senders whose dead
/// predecessor was not cleaned up yet).
pub(crate) const SPARE_SENDERS: usize = 2;
/// Subscribers/listeners per inbox: the owner plus one spare.
pub(crate) const INBOX_RECEIVERS: usize = 2;
/// Extra node slots per inbox service (owner, spares, tools).
pub(crate) const SPARE_NODES: usize = 4;
/// Borrowed samples per subscriber; we copy out and release at once.
pub(crate) const BORROWED_SAMPLES: usize = 2;
/// Loans per publisher; we loan one sample at a time.
pub(crate) const LOANED_SAMPLES: usize = 2;
/// First size of a control sample; grows by powers of two up to max_ctrl_bytes.
pub(crate) const INITIAL_CTRL_SLICE: usize = 4096;

/// Maximum number of simultaneous state watchers per run.
pub const STATE_MAX_WATCHERS: usize = 16;

/// Service limits of one peer's inbox, derived from the layout only.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct InboxLimits {
    pub senders: usize,
    /// Messages one sender may have queued (hot and control together).
    pub buffer: usize,
    pub max_publishers: usize,
    pub max_subscribers: usize,
    pub max_nodes: usize,
    pub max_notifiers: usize,
    pub max_listeners: usize,
}

impl InboxLimits {
    pub fn of(layout: &SwarmLayout, owner: Peer) -> Self {
        let senders = layout.senders_to(owner).len();
        Self {
            senders,
            buffer: hot_buffer_size(senders) + ctrl_buffer_size(senders),
            max_publishers: senders + SPARE_SENDERS,
            max_subscribers: INBOX_RECEIVERS,
            max_nodes: senders + SPARE_NODES,
            max_notifiers: senders + SPARE_SENDERS,
            max_listeners: INBOX_RECEIVERS,
        }
    }
}

/// Service names of `owner`'s inbox: (messages, wake).
pub fn inbox_service_names(owner: Peer) -> (String, String) {
    (
        format!("swarm/{owner}/inbox"),
        format!("swarm/{owner}/wake"),
    )
}

pub const STATE_SERVICE: &str = "swarm/state";
pub const STATE_WAKE_SERVICE: &str = "swarm/state/wake";

pub(crate) fn state_nodes() -> usize {
    STATE_MAX_WATCHERS + 4
}
