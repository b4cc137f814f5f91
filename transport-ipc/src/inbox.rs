//! An endpoint's inbox: its listener and subscriber, the drain that copies delivered
//! messages out of shared memory into a local queue, and the order restored per sender.
//!
//! # Ordering
//!
//! Messages from one sender are delivered in the order they were sent, across
//! both kinds (one queue per sender→receiver connection; each message also
//! carries a per-pair sequence number in its user header, which the receiver
//! checks). There is no order between different senders.

use std::collections::{HashMap, VecDeque};
use std::time::Duration;

use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use shared::transport::{Incoming, Peer, Received, TransportError};

use crate::header::{
    code_peer, code_slot, decode_hot, MsgHeader, FLAG_HOT, FLAG_PROBE, FLAG_PROBE_ACK,
};
use crate::limits::{inbox_service_names, mail_service_name, EVENT_MSG, MAX_SHARDS};
use crate::open::{port_err, wait_err, InboxServices};

/// The next expected sequence number of every sender: by [`peer_slot`] for the peers of
/// the layout (no hashing per message), in a map for any other code a header names.
#[derive(Default)]
struct Reorder {
    expected: Vec<u64>,
    others: HashMap<u32, u64>,
}

impl Reorder {
    fn new(agents: u32) -> Reorder {
        Reorder {
            expected: vec![0; agents as usize + 2],
            others: HashMap::new(),
        }
    }

    fn expected(&self, agents: u32, sender: u32) -> u64 {
        match code_slot(agents, sender) {
            Some(i) => self.expected[i],
            None => self.others.get(&sender).copied().unwrap_or(0),
        }
    }

    fn set_expected(&mut self, agents: u32, sender: u32, seq: u64) {
        match code_slot(agents, sender) {
            Some(i) => self.expected[i] = seq,
            None => {
                self.others.insert(sender, seq);
            }
        }
    }
}

/// How many messages a drain takes at most from the subscriber: the number of
/// notifications the consumed wake-up events count (see [`EVENT_MSG`]), or all
/// ([`u64::MAX`]).
///
/// Why a bound loses nothing: a sender notifies once per delivered message, with the id
/// after the message is in our subscriber. So every notification consumed names a
/// message already receivable; a drain that takes as many messages as it consumed
/// notifications, or stops earlier because the subscriber is empty, has received at
/// least as many messages as notifications were consumed, and every message not yet
/// received still has its notification to come (or pending), which wakes the next
/// drain. The bound spares the last look of an unbounded drain: iceoryx2's `receive`
/// finds "nothing" only after scanning every sender's connection (71 at the world of a
/// 70-agent swarm).
/// Counted by shard: a notification with id `EVENT_MSG + k` names shard `k`
/// (`limits`, "Shards").
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub(crate) struct Pending {
    messages: [u64; MAX_SHARDS],
}

impl Pending {
    pub(crate) const ALL: Pending = Pending {
        messages: [u64::MAX; MAX_SHARDS],
    };

    pub(crate) fn any(self) -> bool {
        self.messages.iter().any(|&m| m > 0)
    }

    fn add(&mut self, id: EventId, count: u64) {
        match id.as_value().checked_sub(EVENT_MSG) {
            Some(k) if k < MAX_SHARDS => self.messages[k] = self.messages[k].saturating_add(count),
            _ => *self = Pending::ALL,
        }
    }
}

/// The transport's own messages a drain found, by their senders' peer codes: probes to
/// answer, and answers to our probes (those peers confirmed their connection).
#[derive(Debug, Default)]
pub(crate) struct Internal {
    pub(crate) probes: Vec<u32>,
    pub(crate) acks: Vec<u32>,
}

impl Internal {
    pub(crate) fn is_empty(&self) -> bool {
        self.probes.is_empty() && self.acks.is_empty()
    }
}

/// The receiving side of an endpoint.
pub(crate) struct Inbox<S: Service> {
    /// The owner.
    me: Peer,
    agents: u32,
    /// Delivered messages with the peer their header names as sender.
    queue: VecDeque<Received>,
    reorder: Reorder,
    /// A drain's messages before they are ordered and queued (kept for its capacity).
    batch: Vec<(MsgHeader, Incoming)>,
    listener: Listener<S>,
    /// One per shard of the inbox, by shard.
    subs: Vec<Subscriber<S, [u8], MsgHeader>>,
}

impl<S: Service> Inbox<S> {
    /// Opens `me`'s listener and subscriber on its inbox `services`, in a layout of
    /// `agents` agents.
    pub(crate) fn open(
        services: &InboxServices<S>,
        me: Peer,
        agents: u32,
    ) -> Result<Self, TransportError> {
        let (_, wake_n) = inbox_service_names(me);
        // Listener first: once a sender sees our subscriber, its
        // notifications must reach us.
        let listener = services
            .wake
            .listener_builder()
            .create()
            .map_err(|e| port_err(&wake_n, "listener", e))?;
        let mut subs = Vec::with_capacity(services.mail.len());
        for (mail, &k) in services.mail.iter().zip(&services.shards) {
            let sub = mail
                .subscriber_builder()
                .create()
                .map_err(|e| port_err(&mail_service_name(me, k), "subscriber", e))?;
            subs.push(sub);
        }
        Ok(Self {
            me,
            agents,
            queue: VecDeque::new(),
            reorder: Reorder::new(agents),
            batch: Vec::new(),
            listener,
            subs,
        })
    }

    /// How many messages are queued.
    pub(crate) fn queued(&self) -> usize {
        self.queue.len()
    }

    /// The next queued message.
    pub(crate) fn pop(&mut self) -> Option<Received> {
        self.queue.pop_front()
    }

    /// Connects the subscriber to every port registered so far.
    pub(crate) fn update_connections(&self) {
        for sub in &self.subs {
            let _ = sub.update_connections();
        }
    }

    /// Consumes pending wake-up events without blocking; says which subscribers they
    /// name.
    pub(crate) fn consume_wakeups(&self) -> Result<Pending, TransportError> {
        let mut pending = Pending::default();
        match self.listener.try_wait(|e| pending.add(e.id, e.count)) {
            Ok(_) => Ok(pending),
            Err(ListenerWaitError::InterruptSignal) => Ok(Pending::ALL),
            Err(e) => Err(wait_err(e)),
        }
    }

    /// Blocks up to `timeout` for wake-up events; what they name (nothing if the wait
    /// ended without an event or a signal interrupted it).
    pub(crate) fn wait(&self, timeout: Duration) -> Result<Pending, TransportError> {
        let mut pending = Pending::default();
        match self
            .listener
            .timed_wait(|e| pending.add(e.id, e.count), timeout)
        {
            Ok(_) => Ok(pending),
            Err(ListenerWaitError::InterruptSignal) => Ok(Pending::default()),
            Err(e) => Err(wait_err(e)),
        }
    }

    /// Copies everything delivered so far out of the subscribers `pending` names
    /// (releasing the shared-memory samples at once) into the local queue, restoring
    /// per-sender order; the transport's own messages found are returned, not queued.
    pub(crate) fn drain(&mut self, pending: Pending) -> Result<Internal, TransportError> {
        let mut batch = std::mem::take(&mut self.batch);
        let r = self.drain_into(&mut batch, pending);
        batch.clear();
        self.batch = batch;
        r
    }

    fn drain_into(
        &mut self,
        batch: &mut Vec<(MsgHeader, Incoming)>,
        pending: Pending,
    ) -> Result<Internal, TransportError> {
        let mut internal = Internal::default();
        self.drain_subscribers(batch, pending)?;
        if batch.is_empty() {
            return Ok(internal);
        }
        // A gap in a sender's sequence means a message it sent earlier is already
        // delivered but was not visible when we drained (one queue per sender keeps
        // them in order, so this is a safeguard): drain fully once more.
        if self.has_gap(batch) {
            self.drain_subscribers(batch, Pending::ALL)?;
        }
        self.order_batch(batch);
        let agents = self.agents;
        for (h, msg) in batch.drain(..) {
            self.reorder
                .set_expected(agents, h.sender, h.seq.wrapping_add(1));
            let from = code_peer(h.sender);
            match h.flags {
                0 => self.queue.push_back(Received { from, msg }),
                FLAG_HOT => match msg {
                    Incoming::Hot(_) => self.queue.push_back(Received { from, msg }),
                    Incoming::Ctrl(b) => tracing::warn!(
                        len = b.len(),
                        sender = h.sender,
                        "hot frame of the wrong length dropped"
                    ),
                },
                FLAG_PROBE => internal.probes.push(h.sender),
                FLAG_PROBE_ACK => internal.acks.push(h.sender),
                f => tracing::warn!(
                    flags = f,
                    sender = h.sender,
                    "unknown internal message dropped"
                ),
            }
        }
        Ok(internal)
    }

    fn drain_subscribers(
        &self,
        batch: &mut Vec<(MsgHeader, Incoming)>,
        pending: Pending,
    ) -> Result<(), TransportError> {
        for (k, sub) in self.subs.iter().enumerate() {
            self.drain_subscriber(k, sub, batch, pending.messages[k])?;
        }
        Ok(())
    }

    /// At most `left` messages of shard `k`'s subscriber `sub` into `batch`.
    fn drain_subscriber(
        &self,
        k: usize,
        sub: &Subscriber<S, [u8], MsgHeader>,
        batch: &mut Vec<(MsgHeader, Incoming)>,
        mut left: u64,
    ) -> Result<(), TransportError> {
        while left > 0 {
            match sub.receive() {
                Ok(Some(s)) => {
                    let h = *s.user_header();
                    let m = match (h.flags, decode_hot(s.payload())) {
                        (FLAG_HOT, Some(f)) => Incoming::Hot(f),
                        _ => Incoming::Ctrl(s.payload().to_vec()),
                    };
                    batch.push((h, m));
                    left -= 1;
                }
                Ok(None) => break,
                Err(e) => {
                    return Err(TransportError::Receive {
                        what: format!("iceoryx2 service `{}`", mail_service_name(self.me, k)),
                        source: Box::new(e),
                    })
                }
            }
        }
        Ok(())
    }

    /// Whether some sender's smallest sequence number in `batch` is beyond the one
    /// expected next from it.
    fn has_gap(&self, batch: &[(MsgHeader, Incoming)]) -> bool {
        let agents = self.agents;
        // Each sender once, at its first message (a batch holds a few messages: the
        // quadratic look-up allocates nothing).
        batch.iter().enumerate().any(|(i, (h, _))| {
            if batch[..i].iter().any(|(g, _)| g.sender == h.sender) {
                return false;
            }
            let min = batch[i..]
                .iter()
                .filter(|(g, _)| g.sender == h.sender)
                .map(|(g, _)| g.seq)
                .min()
                .unwrap_or(h.seq);
            min > self.reorder.expected(agents, h.sender)
        })
    }

    /// Sorts each sender's messages by sequence number, keeping the slots the
    /// senders occupy in the batch (so interleaving between senders stays as
    /// drained).
    fn order_batch(&self, batch: &mut [(MsgHeader, Incoming)]) {
        // Nearly always in order already (one subscriber's messages of one sender are;
        // only a sender's hot and control messages drained apart are not).
        let in_order = batch.iter().enumerate().all(|(i, (h, _))| {
            batch[..i]
                .iter()
                .all(|(g, _)| g.sender != h.sender || g.seq <= h.seq)
        });
        if in_order {
            return;
        }
        let mut slots: HashMap<u32, Vec<usize>> = HashMap::new();
        for (i, (h, _)) in batch.iter().enumerate() {
            slots.entry(h.sender).or_default().push(i);
        }
        for idx in slots.values() {
            if idx.len() < 2
                || idx
                    .windows(2)
                    .all(|w| batch[w[0]].0.seq <= batch[w[1]].0.seq)
            {
                continue;
            }
            let mut items: Vec<(MsgHeader, Incoming)> = idx
                .iter()
                .map(|&i| {
                    std::mem::replace(
                        &mut batch[i],
                        (MsgHeader::default(), Incoming::Ctrl(Vec::new())),
                    )
                })
                .collect();
            items.sort_by_key(|(h, _)| h.seq);
            for (&slot, item) in idx.iter().zip(items) {
                batch[slot] = item;
            }
        }
    }
}
