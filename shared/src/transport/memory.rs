//! In-process backend: the same [`Transport`] contract as [`super::ipc`] on
//! top of `Mutex` + `Condvar` queues, for testing protocol logic with threads
//! instead of processes and shared memory.
//!
//! Semantics mirror the iceoryx2 backend: the same routing rules, the same
//! message-size limit, the same bounded inboxes (a full inbox makes the sender
//! wait up to [`MemoryHub::with_send_timeout`], then fail with
//! [`TransportError::ReceiverFull`]), `NotConnected` / `PeerGone` when the
//! receiver has no live endpoint, a lossy state broadcast that keeps the
//! newest snapshot for late observers, and the sender of every message
//! ([`Transport::last_sender`]: the peer whose endpoint sent it).

use std::collections::{HashMap, HashSet, VecDeque};
use std::sync::{Arc, Condvar, Mutex, MutexGuard, Weak};
use std::time::{Duration, Instant};

use super::ipc::{ctrl_buffer_size, hot_buffer_size, STATE_BUFFER_SIZE};
use super::{
    deadline_after, remaining, HotFrame, Incoming, Peer, StateBroadcast, StateObserver,
    SwarmLayout, Transport, TransportError,
};

/// Default bound on how long a send waits for room in a full inbox.
pub const DEFAULT_SEND_TIMEOUT: Duration = Duration::from_secs(1);

#[derive(Debug)]
struct MailboxState {
    hot: usize,
    ctrl: usize,
    /// Messages with their sender.
    queue: VecDeque<(Peer, Incoming)>,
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
                            hot: 0,
                            ctrl: 0,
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
            return Err(TransportError::PortCreation {
                service: format!("memory/{me}/inbox"),
                port: "inbox",
                reason: "this peer already has a live endpoint".into(),
            });
        }
        st.open = true;
        st.queue.clear();
        st.hot = 0;
        st.ctrl = 0;
        drop(st);
        Ok(MemoryTransport {
            hub: self.clone(),
            me,
            delivered: HashSet::new(),
            last_sender: None,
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
    /// Sender of the message the last `recv` / `try_recv` returned.
    last_sender: Option<Peer>,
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
            let full = if is_hot {
                st.hot >= mb.hot_cap
            } else {
                st.ctrl >= mb.ctrl_cap
            };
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
        if is_hot {
            st.hot += 1;
        } else {
            st.ctrl += 1;
        }
        st.queue.push_back((self.me, msg));
        drop(st);
        mb.arrived.notify_one();
        self.delivered.insert(to);
        Ok(())
    }

    fn pop(st: &mut MailboxState) -> Option<(Peer, Incoming)> {
        let (from, m) = st.queue.pop_front()?;
        match m {
            Incoming::Hot(_) => st.hot -= 1,
            Incoming::Ctrl(_) => st.ctrl -= 1,
        }
        Some((from, m))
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

    fn try_recv(&mut self) -> Result<Option<Incoming>, TransportError> {
        self.last_sender = None;
        let mb = self.mailbox(self.me)?;
        let mut st = lock(&mb.state);
        let m = Self::pop(&mut st);
        drop(st);
        let Some((from, m)) = m else {
            return Ok(None);
        };
        mb.taken.notify_all();
        self.last_sender = Some(from);
        Ok(Some(m))
    }

    fn recv(&mut self, timeout: Duration) -> Result<Option<Incoming>, TransportError> {
        self.last_sender = None;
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
            if let Some((from, m)) = Self::pop(&mut st) {
                drop(st);
                mb.taken.notify_all();
                self.last_sender = Some(from);
                return Ok(Some(m));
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

    fn last_sender(&self) -> Option<Peer> {
        self.last_sender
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
            st.hot = 0;
            st.ctrl = 0;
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

    fn frame(step: u32) -> HotFrame {
        HotFrame {
            kind: 1,
            module: 2,
            episode: 3,
            step,
            a: 4,
            b: 5,
        }
    }

    #[test]
    fn memory_round_trip() {
        let layout = SwarmLayout::new("mem-round-trip", 2, 128);
        let hub = MemoryHub::new(&layout).unwrap();
        let mut world = hub.endpoint(Peer::World).unwrap();
        let agent_hub = hub.clone();
        let t = std::thread::spawn(move || {
            let mut agent = agent_hub.endpoint(Peer::Agent(1)).unwrap();
            // announce, then echo every frame back with step + 1
            agent.send_ctrl(Peer::World, b"hello").unwrap();
            for _ in 0..100 {
                match agent.recv(Duration::from_secs(5)).unwrap() {
                    Some(Incoming::Hot(f)) => agent
                        .send_hot(
                            Peer::World,
                            &HotFrame {
                                step: f.step + 1,
                                ..f
                            },
                        )
                        .unwrap(),
                    other => panic!("unexpected {other:?}"),
                }
            }
        });
        assert_eq!(
            world.recv(Duration::from_secs(5)).unwrap(),
            Some(Incoming::Ctrl(b"hello".to_vec()))
        );
        for i in 0..100 {
            world.send_hot(Peer::Agent(1), &frame(i)).unwrap();
            assert_eq!(
                world.recv(Duration::from_secs(5)).unwrap(),
                Some(Incoming::Hot(frame(i + 1)))
            );
        }
        t.join().unwrap();
        // agent endpoint dropped: world sees PeerGone (it delivered before)
        assert!(matches!(
            world.send_hot(Peer::Agent(1), &frame(0)),
            Err(TransportError::PeerGone { .. })
        ));
        // never-opened agent 0: NotConnected
        assert!(matches!(
            world.send_hot(Peer::Agent(0), &frame(0)),
            Err(TransportError::NotConnected { .. })
        ));
    }

    #[test]
    fn memory_reports_the_sender_of_each_message() {
        let layout = SwarmLayout::new("mem-sender", 3, 64);
        let hub = MemoryHub::new(&layout).unwrap();
        let mut world = hub.endpoint(Peer::World).unwrap();
        let mut coord = hub.endpoint(Peer::Coordinator).unwrap();
        let mut a2 = hub.endpoint(Peer::Agent(2)).unwrap();
        assert_eq!(world.last_sender(), None);
        // A frame in module 0's name, sent by agent 2.
        a2.send_hot(
            Peer::World,
            &HotFrame {
                module: 0,
                ..frame(1)
            },
        )
        .unwrap();
        coord.send_ctrl(Peer::World, b"c").unwrap();
        assert!(world.recv(Duration::from_secs(1)).unwrap().is_some());
        assert_eq!(world.last_sender(), Some(Peer::Agent(2)));
        assert!(world.try_recv().unwrap().is_some());
        assert_eq!(world.last_sender(), Some(Peer::Coordinator));
        assert_eq!(world.try_recv().unwrap(), None);
        assert_eq!(world.last_sender(), None);
        assert_eq!(world.recv(Duration::from_millis(5)).unwrap(), None);
        assert_eq!(world.last_sender(), None);
    }

    #[test]
    fn memory_limits_and_routing() {
        let layout = SwarmLayout::new("mem-limits", 1, 16);
        let hub = MemoryHub::with_send_timeout(&layout, Duration::from_millis(50)).unwrap();
        let mut agent = hub.endpoint(Peer::Agent(0)).unwrap();
        assert!(!agent
            .wait_connected(Peer::World, Duration::from_millis(10))
            .unwrap());
        let mut world = hub.endpoint(Peer::World).unwrap();
        assert!(agent.wait_connected(Peer::World, Duration::MAX).unwrap());
        assert!(hub.endpoint(Peer::World).is_err());
        assert!(matches!(
            agent.send_ctrl(Peer::World, &[0; 17]),
            Err(TransportError::MessageTooLarge { len: 17, max: 16 })
        ));
        agent.send_ctrl(Peer::World, &[7; 16]).unwrap();
        assert_eq!(world.try_recv().unwrap(), Some(Incoming::Ctrl(vec![7; 16])));
        assert!(matches!(
            agent.publish_state(b"x"),
            Err(TransportError::WrongRole { .. })
        ));
        // fill the world's hot inbox: hot_buffer_size(2 senders) frames fit
        let cap = hot_buffer_size(layout.senders_to(Peer::World).len());
        for i in 0..cap {
            agent.send_hot(Peer::World, &frame(i as u32)).unwrap();
        }
        let t0 = Instant::now();
        assert!(matches!(
            agent.send_hot(Peer::World, &frame(0)),
            Err(TransportError::ReceiverFull { .. })
        ));
        assert!(t0.elapsed() >= Duration::from_millis(50));
        let t0 = Instant::now();
        let mut n = 0;
        while world.try_recv().unwrap().is_some() {
            n += 1;
        }
        assert_eq!(n, cap);
        assert_eq!(world.recv(Duration::from_millis(100)).unwrap(), None);
        let waited = t0.elapsed();
        assert!(waited >= Duration::from_millis(100), "{waited:?}");
    }

    #[test]
    fn memory_state_broadcast() {
        let layout = SwarmLayout::new("mem-state", 1, 64);
        let hub = MemoryHub::new(&layout).unwrap();
        let mut world = hub.endpoint(Peer::World).unwrap();
        world.publish_state(b"s0").unwrap(); // nobody watching: fine
        let mut w = hub.watch_state();
        assert_eq!(w.try_next().unwrap(), Some(b"s0".to_vec()));
        for i in 0..10u8 {
            world.publish_state(&[i]).unwrap();
        }
        assert_eq!(w.latest().unwrap(), Some(vec![9]));
        assert_eq!(w.next(Duration::from_millis(20)).unwrap(), None);
    }
}
