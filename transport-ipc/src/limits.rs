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
//! | `swarm/P/inbox-k` | the same, shard `k` ≥ 1 of a large inbox | (see "Shards")         |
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
//! # Shards
//!
//! iceoryx2's `receive` looks at the subscriber's connections (one per sender) from the
//! first until one has data, and finds "nothing" only after all. The world-server's and
//! the coordinator's inboxes have a sender per agent, and they take one message at a
//! time, so each message cost a look at up to N connections: at 1,000 agents 30 % of
//! the world-server's samples were iceoryx2's `receive` (16 % at 300), and the
//! coordinator's wait for every agent's counters grew the same way. Such an inbox is
//! therefore split into [`inbox_shards`] pub-sub services of at most [`SHARD_SENDERS`]
//! senders each (agent `i` sends to shard `i % shards`, the world and the coordinator
//! to shard 0), all behind the one wake service: a sender notifies with the event id of
//! its shard (`EVENT_MSG + shard`), so the owner knows which shards to take how many
//! messages from, and a message costs a look at the connections of its shard only. A
//! sender opens its shard alone (no descriptors for the others). An agent's inbox (two
//! senders, or a few neighbours more when modules agree) is one shard.
//!
//! # Limits
//!
//! Limits are derived from the layout only (see [`InboxLimits`]) and every
//! process opens every service with `open_or_create` and the *same explicit*
//! settings. (Opening an existing service treats the settings as minimums and
//! the creator's values win; since all values are identical, whoever creates
//! first makes no difference.) With `s` = number of senders to the inbox
//! (`agents + 1` for world and coordinator, `2` for an agent) and `k` the senders of
//! one shard:
//! buffer `(s + 16) + (2s + 16)` (at most 32 + 64: the hot and control buffers of
//! [`shared::transport`]) per connection (one sender's queue), history 0, publishers `k + 2`,
//! subscribers 2 (owner + one spare for a restarted owner), nodes `k + 4`; on the wake
//! service notifiers `s + 2`, listeners 2, nodes `s + 4`.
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
/// Greatest event id of a one-shard inbox and of the state broadcast (services are
/// created with this maximum; a sharded inbox's is `EVENT_MSG + shards - 1`). Keep it
/// small: every listener wake-up scans all ids; iceoryx2's default of 255 cost ~5 us per
/// ping-pong round trip.
pub(crate) const EVENT_ID_MAX: usize = 7;
/// Most senders per shard of an inbox ([`inbox_shards`]).
pub const SHARD_SENDERS: usize = 32;
/// Most shards of an inbox (4,096 agents: 128 senders a shard).
pub const MAX_SHARDS: usize = 32;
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

/// Service limits of one peer's inbox, derived from the layout only (`max_publishers`
/// and the pub-sub's `max_nodes`: those of its largest shard).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct InboxLimits {
    pub senders: usize,
    /// Pub-sub services the inbox is split into ([`inbox_shards`]).
    pub shards: usize,
    /// Greatest event id its wake service takes.
    pub event_id_max: usize,
    /// Nodes of the wake service (every sender's and the owner's).
    pub max_wake_nodes: usize,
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
        let all = layout.senders_to(owner);
        let senders = all.len();
        let shards = inbox_shards(senders);
        let mut per_shard = vec![0usize; shards];
        for &p in &all {
            per_shard[shard_of(shards, p)] += 1;
        }
        let largest = per_shard.into_iter().max().unwrap_or(0);
        Self {
            senders,
            shards,
            event_id_max: EVENT_ID_MAX.max(EVENT_MSG + shards - 1),
            max_wake_nodes: senders + SPARE_NODES,
            buffer: hot_buffer_size(senders) + ctrl_buffer_size(senders),
            max_publishers: largest + SPARE_SENDERS,
            max_subscribers: INBOX_RECEIVERS,
            max_nodes: largest + SPARE_NODES,
            max_notifiers: senders + SPARE_SENDERS,
            max_listeners: INBOX_RECEIVERS,
        }
    }
}

/// Pub-sub services an inbox of `senders` senders is split into (see "Shards").
pub fn inbox_shards(senders: usize) -> usize {
    senders.div_ceil(SHARD_SENDERS).clamp(1, MAX_SHARDS)
}

/// The shard of an inbox of `shards` shards that `sender` sends to.
pub fn shard_of(shards: usize, sender: Peer) -> usize {
    match sender {
        Peer::Agent(i) => i as usize % shards.max(1),
        _ => 0,
    }
}

/// The event id a sender to shard `shard` notifies with.
pub(crate) fn shard_event(shard: usize) -> usize {
    EVENT_MSG + shard
}

/// Service names of `owner`'s inbox: (messages of shard 0, wake).
pub fn inbox_service_names(owner: Peer) -> (String, String) {
    (mail_service_name(owner, 0), format!("swarm/{owner}/wake"))
}

/// The pub-sub service of shard `shard` of `owner`'s inbox.
pub fn mail_service_name(owner: Peer, shard: usize) -> String {
    match shard {
        0 => format!("swarm/{owner}/inbox"),
        k => format!("swarm/{owner}/inbox-{k}"),
    }
}

pub const STATE_SERVICE: &str = "swarm/state";
pub const STATE_WAKE_SERVICE: &str = "swarm/state/wake";

pub(crate) fn state_nodes() -> usize {
    STATE_MAX_WATCHERS + 4
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_large_inbox_is_split_into_shards_of_at_most_shard_senders() {
        for agents in [1u32, 6, 31, 32, 70, 300, 1000, 4096] {
            let layout = SwarmLayout::new(format!("shards-{agents}"), agents, 1 << 16);
            let lim = InboxLimits::of(&layout, Peer::World);
            assert_eq!(lim.senders, agents as usize + 1);
            assert_eq!(lim.shards, inbox_shards(lim.senders));
            assert!((1..=MAX_SHARDS).contains(&lim.shards));
            // every shard's senders fit its publishers; below 4,096 agents at most
            // SHARD_SENDERS of them
            let mut per = vec![0usize; lim.shards];
            for p in layout.senders_to(Peer::World) {
                per[shard_of(lim.shards, p)] += 1;
            }
            assert!(per
                .iter()
                .all(|&k| k > 0 && k + SPARE_SENDERS <= lim.max_publishers));
            if lim.senders <= SHARD_SENDERS * MAX_SHARDS {
                assert!(lim.max_publishers - SPARE_SENDERS <= SHARD_SENDERS + 1);
            }
            // the wake service takes every shard's event id, and every sender
            assert!(shard_event(lim.shards - 1) <= lim.event_id_max);
            assert_eq!(lim.max_notifiers, lim.senders + SPARE_SENDERS);
        }
        // an agent's inbox (the world and the coordinator send to it) is one shard
        let layout = SwarmLayout::new("shards-agent", 1000, 1 << 16);
        let lim = InboxLimits::of(&layout, Peer::Agent(7));
        assert_eq!((lim.shards, lim.event_id_max), (1, EVENT_ID_MAX));
        assert_eq!(
            mail_service_name(Peer::World, 0),
            inbox_service_names(Peer::World).0
        );
        assert_ne!(
            mail_service_name(Peer::World, 1),
            mail_service_name(Peer::World, 0)
        );
    }
}
