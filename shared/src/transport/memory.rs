//! In-process backend: the same [`Transport`] contract as the iceoryx2 backend (crate
//! `transport-ipc`) on top of `Mutex` + `Condvar` queues, for testing protocol logic with
//! threads instead of processes and shared memory.
//!
//! Semantics mirror the iceoryx2 backend: the same routing rules, the same
//! message-size limit, the same bounded inboxes (room for the same number of
//! hot frames and of control messages *from each sender*, as iceoryx2 keeps one
//! queue per publisher; a full inbox makes the sender wait up to
//! [`MemoryHub::with_send_timeout`], then fail with
//! [`TransportError::ReceiverFull`]), `NotConnected` / `PeerGone` when the
//! receiver has no live endpoint, a lossy state broadcast that keeps the
//! newest snapshot for late observers, and the sender of every message
//! ([`Received::from`]: the peer whose endpoint sent it).

use std::collections::{HashMap, HashSet, VecDeque};
use std::sync::{Arc, Condvar, Mutex, MutexGuard, Weak};
use std::time::{Duration, Instant};

use super::{ctrl_buffer_size, hot_buffer_size, STATE_BUFFER_SIZE};
use super::{
    deadline_after, remaining, HotFrame, Incoming, Peer, Received, StateBroadcast, StateObserver,
    SwarmLayout, Transport, TransportError,
};

/// Default bound on how long a send waits for room in a full inbox.
pub const DEFAULT_SEND_TIMEOUT: Duration = Duration::from_secs(1);

#[derive(Debug)]
struct MailboxState {
    /// Hot frames and control messages queued, by sender.
    hot: HashMap<Peer, usize>,
    ctrl: HashMap<Peer, usize>,
    /// Messages with their sender.
    queue: VecDeque<Received>,
    open: bool,
}

#[derive(Debug)]
struct Mailbox {
    hot_cap: usize,
    ctrl_cap: usize,
    state: Mutex<MailboxState>,
    /// Signalled when a message arrives (wakes the owner).
    arrived: Condvar,
    /// Signalled when the owner takes a message (wakes blocked senders).
    taken: Condvar,
}

#[derive(Debug, Default)]
struct StateBus {
    last: Option<Vec<u8>>,
    watchers: Vec<Weak<WatchQueue>>,
}

#[derive(Debug, Default)]
struct WatchQueue {
    queue: Mutex<VecDeque<Vec<u8>>>,
    arrived: Condvar,
}

#[derive(Debug)]
struct HubInner {
    layout: SwarmLayout,
    send_timeout: Duration,
    mailboxes: HashMap<Peer, Mailbox>,
    state: Mutex<StateBus>,
}

/// Shared in-process "swarm": hand out one endpoint per peer. Cheap to clone,
/// `Send + Sync`.
#[derive(Clone, Debug)]
pub struct MemoryHub {
    inner: Arc<HubInner>,
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    // A panic while holding one of these locks cannot leave the queue in a
    // broken state (all updates are single push/pop), so poisoning is ignored.
    m.lock().unwrap_or_else(|p| p.into_inner())
}

impl MemoryHub {
    pub fn new(layout: &SwarmLayout) -> Result<Self, TransportError> {
        Self::with_send_timeout(layout, DEFAULT_SEND_TIMEOUT)
    }

    pub fn with_send_timeout(
        layout: &SwarmLayout,
        send_timeout: Duration,
    ) -> Result<Self, TransportError> {
        layout.validate()?;
        let mailboxes = layout
            .peers()
            .map(|p| {
                let senders = layout.senders_to(p).len();
                (
                    p,
                    Mailbox {
                        hot_cap: hot_buffer_size(senders),
                        ctrl_cap: ctrl_buffer_size(senders),
                        state: Mutex::new(MailboxState {
                            hot: HashMap::new(),
                            ctrl: HashMap::new(),
                            queue: VecDeque::new(),
                            open: false,
                        }),
                        arrived: Condvar::new(),
                        taken: Condvar::new(),
                    },
                )
            })
            .collect();
        Ok(Self {
            inner: Arc::new(HubInner {
                layout: layout.clone(),
                send_timeout,
                mailboxes,
                state: Mutex::new(StateBus::default()),
            }),
        })
    }

    pub fn layout(&self) -> &SwarmLayout {
        &self.inner.layout
    }

    /// Opens `me`'s endpoint. One live endpoint per peer at a time.
    pub fn endpoint(&self, me: Peer) -> Result<MemoryTransport, TransportError> {
        let mb = self
            .inner
            .mailboxes
            .get(&me)
            .ok_or(TransportError::UnknownPeer { peer: me })?;
        let mut st = lock(&mb.state);
        if st.open {
            return Err(TransportError::Open {
                what: format!("the in-memory inbox of {me}"),
                source: "this peer already has a live endpoint".into(),
            });
        }
        st.open = true;
        st.queue.clear();
        st.hot.clear();
        st.ctrl.clear();
        drop(st);
        Ok(MemoryTransport {
            hub: self.clone(),
            me,
            delivered: HashSet::new(),
        })
    }

    /// Starts observing the state broadcast; the newest state published so far
    /// (if any) is delivered first.
    pub fn watch_state(&self) -> MemoryStateWatcher {
        let q = Arc::new(WatchQueue::default());
        let mut bus = lock(&self.inner.state);
        if let Some(last) = &bus.last {
            lock(&q.queue).push_back(last.clone());
        }
        bus.watchers.push(Arc::downgrade(&q));
        MemoryStateWatcher { queue: q }
    }
}

/// One peer's endpoint on a [`MemoryHub`]. `Send`, not `Sync`.
#[derive(Debug)]
pub struct MemoryTransport {
    hub: MemoryHub,
    me: Peer,
    delivered: HashSet<Peer>,
}

impl MemoryTransport {
    fn mailbox(&self, peer: Peer) -> Result<&Mailbox, TransportError> {
        self.hub
            .inner
            .mailboxes
            .get(&peer)
            .ok_or(TransportError::UnknownPeer { peer })
    }

    fn deliver(&mut self, to: Peer, msg: Incoming) -> Result<(), TransportError> {
        self.hub.inner.layout.check_route(self.me, to)?;
        let timeout = self.hub.inner.send_timeout;
        let mb = self.mailbox(to)?;
        let is_hot = matches!(msg, Incoming::Hot(_));
        let start = Instant::now();
        let mut st = lock(&mb.state);
        loop {
            if !st.open {
                return Err(if self.delivered.contains(&to) {
                    TransportError::PeerGone { peer: to }
                } else {
                    TransportError::NotConnected { to }
                });
            }
            let (queued, cap) = if is_hot {
                (&st.hot, mb.hot_cap)
            } else {
                (&st.ctrl, mb.ctrl_cap)
            };
            let full = queued.get(&self.me).copied().unwrap_or(0) >= cap;
            if !full {
                break;
            }
            let waited = start.elapsed();
            if waited >= timeout {
                return Err(TransportError::ReceiverFull { to, waited });
            }
            st = mb
                .taken
                .wait_timeout(st, timeout - waited)
                .unwrap_or_else(|p| p.into_inner())
                .0;
        }
        let queued = if is_hot { &mut st.hot } else { &mut st.ctrl };
        *queued.entry(self.me).or_insert(0) += 1;
        st.queue.push_back(Received { from: self.me, msg });
        drop(st);
        mb.arrived.notify_one();
        self.delivered.insert(to);
        Ok(())
    }

    fn pop(st: &mut MailboxState) -> Option<Received> {
        let r = st.queue.pop_front()?;
        let queued = match r.msg {
            Incoming::Hot(_) => &mut st.hot,
            Incoming::Ctrl(_) => &mut st.ctrl,
        };
        if let Some(n) = queued.get_mut(&r.from) {
            *n -= 1;
        }
        Some(r)
    }
}

impl Transport for MemoryTransport {
    fn me(&self) -> Peer {
        self.me
    }

    fn send_hot(&mut self, to: Peer, frame: &HotFrame) -> Result<(), TransportError> {
        self.deliver(to, Incoming::Hot(*frame))
    }

    fn send_ctrl(&mut self, to: Peer, bytes: &[u8]) -> Result<(), TransportError> {
        let max = self.hub.inner.layout.max_ctrl_bytes;
        if bytes.len() > max {
            return Err(TransportError::MessageTooLarge {
                len: bytes.len(),
                max,
            });
        }
        self.deliver(to, Incoming::Ctrl(bytes.to_vec()))
    }

    fn try_recv(&mut self) -> Result<Option<Received>, TransportError> {
        let mb = self.mailbox(self.me)?;
        let mut st = lock(&mb.state);
        let r = Self::pop(&mut st);
        drop(st);
        if r.is_some() {
            mb.taken.notify_all();
        }
        Ok(r)
    }

    fn recv(&mut self, timeout: Duration) -> Result<Option<Received>, TransportError> {
        let me = self.me;
        let mb = self
            .hub
            .inner
            .mailboxes
            .get(&me)
            .ok_or(TransportError::UnknownPeer { peer: me })?;
        let deadline = deadline_after(timeout);
        let mut st = lock(&mb.state);
        loop {
            if let Some(r) = Self::pop(&mut st) {
                drop(st);
                mb.taken.notify_all();
                return Ok(Some(r));
            }
            let left = remaining(deadline);
            if left.is_zero() {
                return Ok(None);
            }
            st = mb
                .arrived
                .wait_timeout(st, left)
                .unwrap_or_else(|p| p.into_inner())
                .0;
        }
    }

    fn wait_connected(&mut self, to: Peer, timeout: Duration) -> Result<bool, TransportError> {
        self.hub.inner.layout.check_route(self.me, to)?;
        let mb = self.mailbox(to)?;
        let deadline = deadline_after(timeout);
        loop {
            if lock(&mb.state).open {
                return Ok(true);
            }
            let left = remaining(deadline);
            if left.is_zero() {
                return Ok(false);
            }
            std::thread::sleep(left.min(Duration::from_millis(2)));
        }
    }

    fn peer_alive(&self, peer: Peer) -> Result<bool, TransportError> {
        Ok(lock(&self.mailbox(peer)?.state).open)
    }
}

impl StateBroadcast for MemoryTransport {
    fn publish_state(&mut self, bytes: &[u8]) -> Result<(), TransportError> {
        if self.me != Peer::World {
            return Err(TransportError::WrongRole {
                peer: self.me,
                op: "publish_state",
            });
        }
        let max = self.hub.inner.layout.max_ctrl_bytes;
        if bytes.len() > max {
            return Err(TransportError::MessageTooLarge {
                len: bytes.len(),
                max,
            });
        }
        let mut bus = lock(&self.hub.inner.state);
        bus.last = Some(bytes.to_vec());
        bus.watchers.retain(|w| {
            let Some(q) = w.upgrade() else { return false };
            let mut queue = lock(&q.queue);
            if queue.len() >= STATE_BUFFER_SIZE {
                queue.pop_front();
            }
            queue.push_back(bytes.to_vec());
            drop(queue);
            q.arrived.notify_all();
            true
        });
        Ok(())
    }
}

impl Drop for MemoryTransport {
    fn drop(&mut self) {
        if let Some(mb) = self.hub.inner.mailboxes.get(&self.me) {
            let mut st = lock(&mb.state);
            st.open = false;
            st.queue.clear();
            st.hot.clear();
            st.ctrl.clear();
            drop(st);
            // Blocked senders must notice the receiver is gone.
            mb.taken.notify_all();
        }
    }
}

/// Observer of a [`MemoryHub`]'s state broadcast.
#[derive(Debug)]
pub struct MemoryStateWatcher {
    queue: Arc<WatchQueue>,
}

impl StateObserver for MemoryStateWatcher {
    fn try_next(&mut self) -> Result<Option<Vec<u8>>, TransportError> {
        Ok(lock(&self.queue.queue).pop_front())
    }

    fn next(&mut self, timeout: Duration) -> Result<Option<Vec<u8>>, TransportError> {
        let deadline = deadline_after(timeout);
        let mut q = lock(&self.queue.queue);
        loop {
            if let Some(s) = q.pop_front() {
                return Ok(Some(s));
            }
            let left = remaining(deadline);
            if left.is_zero() {
                return Ok(None);
            }
            q = self
                .queue
                .arrived
                .wait_timeout(q, left)
                .unwrap_or_else(|p| p.into_inner())
                .0;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The in-memory backend under the transport contract.
    #[derive(Clone)]
    struct MemoryFabric(MemoryHub);

    impl crate::transport::contract::Fabric for MemoryFabric {
        type T = MemoryTransport;
        type W = MemoryStateWatcher;
        type Guard = ();

        fn new(layout: &SwarmLayout, send_timeout: Duration) -> (Self, ()) {
            let hub = MemoryHub::with_send_timeout(layout, send_timeout).expect("a valid layout");
            (MemoryFabric(hub), ())
        }

        fn open(&self, me: Peer) -> Result<MemoryTransport, TransportError> {
            self.0.endpoint(me)
        }

        fn watch(&self) -> Result<MemoryStateWatcher, TransportError> {
            Ok(self.0.watch_state())
        }
    }

    mod contract {
        crate::contract_tests!(super::MemoryFabric, crate::transport::unique_run_id);
    }

    /// One live endpoint per peer at a time (the memory backend's own rule).
    #[test]
    fn one_live_endpoint_per_peer() {
        let hub = MemoryHub::new(&SwarmLayout::new("mem-one", 1, 16)).unwrap();
        let world = hub.endpoint(Peer::World).unwrap();
        assert!(matches!(
            hub.endpoint(Peer::World),
            Err(TransportError::Open { .. })
        ));
        drop(world);
        assert!(hub.endpoint(Peer::World).is_ok());
    }
}
