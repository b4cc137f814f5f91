//! One peer's endpoint on Zenoh: a session, its inbox (a subscriber whose samples go to a
//! queue the application takes from), its liveliness token, and a publisher per peer it
//! sends to. See the crate's documentation for the topology, the flow control and epochs.

use crate::keys;
use crate::live::{LiveView, PeerState};
use crate::session::{epoch_now, lock, open_err, open_session, ZenohOptions, NO_STATE_YET};
use crate::wire::{self, Header, Kind};
use shared::transport::{ctrl_buffer_size, hot_buffer_size};
use shared::transport::{
    HotFrame, Incoming, Peer, Received, StateBroadcast, SwarmLayout, Transport, TransportError,
};
use std::collections::{HashMap, VecDeque};
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};
use zenoh::liveliness::LivelinessToken;
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::qos::{CongestionControl, Priority, Reliability};
use zenoh::query::Queryable;
use zenoh::sample::SampleKind;
use zenoh::{Session, Wait};

/// The publisher to one peer's inbox.
struct Outbox {
    /// The receiver's endpoint.
    epoch: u64,
    publisher: Publisher<'static>,
    /// The receiver's inbox was seen matching (the link to it is up).
    matched: bool,
}

/// Messages sent to one peer and acknowledged by it, per kind (hot, control).
#[derive(Clone, Copy, Debug, Default)]
struct Credit {
    /// The receiver's endpoint these counts are for.
    epoch: u64,
    sent: [u64; 2],
    acked: [u64; 2],
}

/// Messages taken from one sender's endpoint, and how many of them were acknowledged.
#[derive(Clone, Copy, Debug, Default)]
struct Taken {
    taken: [u64; 2],
    acked: [u64; 2],
}

struct Queued {
    from: Peer,
    epoch: u64,
    msg: Incoming,
}

#[derive(Default)]
struct Inbox {
    queue: VecDeque<Queued>,
    /// Samples refused: undecodable, from outside the layout or against its routes, from
    /// an endpoint older than the sender's newest, or meant for an earlier endpoint.
    refused: u64,
}

/// What the endpoint shares with its subscribers' callbacks (Zenoh's threads).
struct Shared {
    me: Peer,
    epoch: u64,
    layout: SwarmLayout,
    inbox: Mutex<Inbox>,
    arrived: Condvar,
    credit: Mutex<HashMap<Peer, Credit>>,
    credited: Condvar,
    /// What the application took from each sender's endpoint (the credit queryable
    /// answers from it).
    taken: Mutex<HashMap<(Peer, u64), Taken>>,
    live: Mutex<LiveView>,
    live_changed: Condvar,
}

fn slot(k: Kind) -> usize {
    usize::from(k != Kind::Hot)
}

impl Shared {
    /// Waits up to `timeout` until `ready` answers from what this endpoint knows of the
    /// run's peers (asked at once, then each time that changes); `None` after `timeout`.
    fn wait_live<R>(
        &self,
        timeout: Duration,
        mut ready: impl FnMut(&LiveView) -> Option<R>,
    ) -> Option<R> {
        let deadline = Instant::now() + timeout;
        let mut live = lock(&self.live);
        loop {
            if let Some(r) = ready(&live) {
                return Some(r);
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return None;
            }
            live = self
                .live_changed
                .wait_timeout(live, left)
                .unwrap_or_else(|p| p.into_inner())
                .0;
        }
    }

    fn refuse(&self, why: &dyn std::fmt::Display) {
        lock(&self.inbox).refused += 1;
        tracing::debug!(me = %self.me, "sample refused: {why}");
    }

    /// A sample of the inbox.
    fn on_sample(&self, bytes: &[u8]) {
        let (h, body) = match wire::decode(bytes) {
            Ok(x) => x,
            Err(e) => return self.refuse(&e),
        };
        if !self.layout.may_send(h.from, self.me) {
            return self.refuse(&format!("{} does not send to {}", h.from, self.me));
        }
        if h.to_epoch != self.epoch {
            return self.refuse(&format!(
                "{:?} of {} meant for endpoint {} of {}, this is {}",
                h.kind, h.from, h.to_epoch, self.me, self.epoch
            ));
        }
        let fresh = lock(&self.live).note_message(h.from, h.epoch);
        if !fresh {
            return self.refuse(&format!(
                "{:?} of {}'s endpoint {}, superseded by a newer one",
                h.kind, h.from, h.epoch
            ));
        }
        let msg = match h.kind {
            Kind::Ack => {
                let (hot, ctrl) = wire::ack_counts(body);
                let mut credit = lock(&self.credit);
                if let Some(c) = credit.get_mut(&h.from).filter(|c| c.epoch == h.epoch) {
                    c.acked[0] = c.acked[0].max(hot);
                    c.acked[1] = c.acked[1].max(ctrl);
                }
                drop(credit);
                self.credited.notify_all();
                return;
            }
            Kind::Hot => Incoming::Hot(wire::hot_frame(body)),
            Kind::Ctrl => Incoming::Ctrl(body.to_vec()),
        };
        lock(&self.inbox).queue.push_back(Queued {
            from: h.from,
            epoch: h.epoch,
            msg,
        });
        self.arrived.notify_one();
    }

    /// A sender out of room asks what this endpoint took from it (payload: its peer code
    /// and its endpoint's epoch); the answer is an acknowledgement's body.
    fn on_credit_query(&self, query: &zenoh::query::Query) {
        let Some(b) = query.payload().map(|p| p.to_bytes()) else {
            return;
        };
        if b.len() != 12 {
            return;
        }
        let mut code = [0; 4];
        code.copy_from_slice(&b[..4]);
        let mut epoch = [0; 8];
        epoch.copy_from_slice(&b[4..]);
        let from = wire::peer_of(u32::from_le_bytes(code));
        let t = lock(&self.taken)
            .get(&(from, u64::from_le_bytes(epoch)))
            .copied()
            .unwrap_or_default();
        let body = wire::ack_body(t.taken[0], t.taken[1]);
        if let Err(e) = query.reply(query.key_expr().clone(), body.to_vec()).wait() {
            tracing::debug!(error = %e, "credit not sent");
        }
    }

    /// A liveliness token appeared or vanished.
    fn on_token(&self, key: &str, put: bool) {
        let Some((p, epoch)) = keys::parse_alive(key) else {
            return;
        };
        let mut live = lock(&self.live);
        if put {
            live.token_put(p, epoch);
        } else {
            live.token_gone(p, epoch);
        }
        drop(live);
        self.live_changed.notify_all();
        // A waiting receiver must notice that it was superseded.
        self.arrived.notify_all();
    }

    /// An error if a newer endpoint of this peer is in the run.
    fn check_superseded(&self) -> Result<(), TransportError> {
        match lock(&self.live).newest(self.me) {
            Some(by) if by > self.epoch => Err(TransportError::Superseded {
                peer: self.me,
                epoch: self.epoch,
                by,
            }),
            _ => Ok(()),
        }
    }
}

/// One peer's endpoint of a swarm on Zenoh. `Send`.
pub struct ZenohTransport {
    shared: Arc<Shared>,
    opts: ZenohOptions,
    run: String,
    session: Session,
    publishers: HashMap<Peer, Outbox>,
    seq: HashMap<Peer, u64>,
    /// The world's newest state (its queryable answers late observers with it).
    last_state: Arc<Mutex<Option<Vec<u8>>>>,
    state_pub: Option<Publisher<'static>>,
    // Declarations that live as long as the endpoint (dropping them undeclares them).
    token: Option<LivelinessToken>,
    _inbox: Subscriber<()>,
    _credit: Queryable<()>,
    _live: Subscriber<()>,
    _state_last: Option<Queryable<()>>,
}

impl ZenohTransport {
    /// Opens `me`'s endpoint of the swarm `layout`: its session (connecting and listening
    /// as `opts` say), its inbox, its view of who is alive, then its liveliness token.
    pub fn open(
        layout: &SwarmLayout,
        me: Peer,
        opts: &ZenohOptions,
    ) -> Result<ZenohTransport, TransportError> {
        layout.validate()?;
        if !layout.contains(me) {
            return Err(TransportError::UnknownPeer { peer: me });
        }
        let session = open_session(opts)?;
        Self::on_session(session, layout, me, opts)
    }

    /// [`ZenohTransport::open`] on a session opened already.
    pub fn on_session(
        session: Session,
        layout: &SwarmLayout,
        me: Peer,
        opts: &ZenohOptions,
    ) -> Result<ZenohTransport, TransportError> {
        let run = keys::run_chunk(&layout.run_id);
        let epoch = opts.epoch.unwrap_or_else(epoch_now);
        let shared = Arc::new(Shared {
            me,
            epoch,
            layout: layout.clone(),
            inbox: Mutex::new(Inbox::default()),
            arrived: Condvar::new(),
            credit: Mutex::new(HashMap::new()),
            credited: Condvar::new(),
            taken: Mutex::new(HashMap::new()),
            live: Mutex::new(LiveView::default()),
            live_changed: Condvar::new(),
        });
        let s = shared.clone();
        let inbox = session
            .declare_subscriber(keys::inbox(&run, me, epoch))
            .callback(move |sample| s.on_sample(&sample.payload().to_bytes()))
            .wait()
            .map_err(|e| open_err(format!("the inbox of {me}"), e))?;
        let s = shared.clone();
        let credit = session
            .declare_queryable(keys::credit(&run, me, epoch))
            .callback(move |query| s.on_credit_query(&query))
            .wait()
            .map_err(|e| open_err(format!("the credit queryable of {me}"), e))?;
        let s = shared.clone();
        let live = session
            .liveliness()
            .declare_subscriber(keys::alive_all(&run))
            .history(true)
            .callback(move |sample| {
                s.on_token(sample.key_expr().as_str(), sample.kind() == SampleKind::Put)
            })
            .wait()
            .map_err(|e| open_err("the liveliness subscriber", e))?;
        let last_state = Arc::new(Mutex::new(None::<Vec<u8>>));
        let (state_pub, state_last) = if me == Peer::World {
            let publisher = session
                .declare_publisher(keys::state(&run))
                .congestion_control(CongestionControl::Drop)
                .reliability(Reliability::Reliable)
                .priority(Priority::DataLow)
                .wait()
                .map_err(|e| open_err("the state broadcast", e))?;
            let last = last_state.clone();
            let key = keys::state_last(&run);
            let q = session
                .declare_queryable(&key)
                .callback(move |query| {
                    // No state yet is an answer too: the observer then knows it is linked
                    // to the world.
                    let sent = match lock(&last).clone() {
                        Some(state) => query.reply(query.key_expr().clone(), state).wait(),
                        None => query.reply_err(NO_STATE_YET).wait(),
                    };
                    if let Err(e) = sent {
                        tracing::debug!(error = %e, "newest state not sent to an observer");
                    }
                })
                .wait()
                .map_err(|e| open_err("the newest-state queryable", e))?;
            (Some(publisher), Some(q))
        } else {
            (None, None)
        };
        let token = session
            .liveliness()
            .declare_token(keys::alive(&run, me, epoch))
            .wait()
            .map_err(|e| open_err(format!("the liveliness token of {me}"), e))?;
        tracing::debug!(%me, epoch, zid = %session.zid(), "zenoh endpoint open");
        Ok(ZenohTransport {
            shared,
            opts: opts.clone(),
            run,
            session,
            publishers: HashMap::new(),
            seq: HashMap::new(),
            last_state,
            state_pub,
            token: Some(token),
            _inbox: inbox,
            _credit: credit,
            _live: live,
            _state_last: state_last,
        })
    }

    /// The run's id.
    pub fn run_id(&self) -> &str {
        &self.shared.layout.run_id
    }

    /// This endpoint's epoch.
    pub fn epoch(&self) -> u64 {
        self.shared.epoch
    }

    /// The session (for declarations of the caller's own: a coordinator's join service).
    pub fn session(&self) -> &Session {
        &self.session
    }

    /// The endpoints this session listens on, as others can reach them (the actual
    /// ports of `:0` endpoints).
    pub fn locators(&self) -> Vec<String> {
        self.session
            .info()
            .locators()
            .wait()
            .into_iter()
            .map(|l| l.to_string())
            .collect()
    }

    /// Samples refused so far (see the crate's documentation).
    pub fn refused(&self) -> u64 {
        lock(&self.shared.inbox).refused
    }

    /// What this endpoint knows of `peer`: alive (with its newest endpoint's epoch), gone,
    /// or not seen yet.
    pub fn peer_state(&self, peer: Peer) -> PeerState {
        lock(&self.shared.live).state(peer)
    }

    /// A handle that tells, from any thread, what this endpoint knows of the run's peers.
    pub fn live_handle(&self) -> LiveHandle {
        LiveHandle {
            shared: self.shared.clone(),
        }
    }

    /// The epoch of `to`'s current endpoint: at once if it is alive, after up to the
    /// connect grace if it was not seen yet; an error if it went away or never came.
    fn dest_epoch(&self, to: Peer) -> Result<u64, TransportError> {
        self.shared
            .wait_live(self.opts.connect_grace, |live| match live.state(to) {
                PeerState::Alive(e) => Some(Ok(e)),
                PeerState::Gone(_) => Some(Err(TransportError::PeerGone { peer: to })),
                PeerState::Unknown => None,
            })
            .unwrap_or(Err(TransportError::NotConnected { to }))
    }

    fn cap(&self, of: Peer, k: Kind) -> u64 {
        let senders = self.shared.layout.senders_to(of).len();
        (if k == Kind::Hot {
            hot_buffer_size(senders)
        } else {
            ctrl_buffer_size(senders)
        }) as u64
    }

    /// The publisher to `to`'s endpoint of `epoch` (declared on first use).
    fn outbox(&mut self, to: Peer, epoch: u64) -> Result<&mut Outbox, TransportError> {
        if self.publishers.get(&to).is_none_or(|o| o.epoch != epoch) {
            let p = self
                .session
                .declare_publisher(keys::inbox(&self.run, to, epoch))
                .congestion_control(CongestionControl::Block)
                .reliability(Reliability::Reliable)
                .priority(Priority::Data)
                .express(true)
                .wait()
                .map_err(|e| TransportError::Send {
                    to,
                    what: "declaring the publisher",
                    source: e.to_string().into(),
                })?;
            self.publishers.insert(
                to,
                Outbox {
                    epoch,
                    publisher: p,
                    matched: false,
                },
            );
        }
        Ok(self.publishers.get_mut(&to).expect("just inserted"))
    }

    /// Waits up to the connect grace until this session knows the inbox of `to`'s
    /// endpoint `epoch` (Zenoh peers forward nothing for others: until the direct link
    /// to `to` is up and its declarations have arrived, a sample would be lost).
    fn ensure_linked(&mut self, to: Peer, epoch: u64) -> Result<(), TransportError> {
        let grace = self.opts.connect_grace;
        let o = self.outbox(to, epoch)?;
        if o.matched {
            return Ok(());
        }
        let start = Instant::now();
        loop {
            let matching = o
                .publisher
                .matching_status()
                .wait()
                .map(|m| m.matching())
                .map_err(|e| TransportError::Send {
                    to,
                    what: "asking for the receiver's inbox",
                    source: e.to_string().into(),
                })?;
            if matching {
                o.matched = true;
                return Ok(());
            }
            if start.elapsed() >= grace {
                return Err(TransportError::NotConnected { to });
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    }

    /// Asks `to`'s endpoint `epoch` what it took from this one (waiting at most `left`),
    /// and takes the answer as an acknowledgement.
    fn ask_credit(&self, to: Peer, epoch: u64, left: Duration) -> Result<(), TransportError> {
        let mut me = wire::peer_code(self.shared.me).to_le_bytes().to_vec();
        me.extend_from_slice(&self.shared.epoch.to_le_bytes());
        let err = |e: zenoh::Error| TransportError::Send {
            to,
            what: "asking for room in the inbox",
            source: e.to_string().into(),
        };
        let replies = self
            .session
            .get(keys::credit(&self.run, to, epoch))
            .payload(me)
            .timeout(left)
            .wait()
            .map_err(err)?;
        while let Ok(reply) = replies.recv() {
            let Ok(sample) = reply.result() else { continue };
            let b = sample.payload().to_bytes();
            if b.len() != 16 {
                continue;
            }
            let (hot, ctrl) = wire::ack_counts(&b);
            let mut credit = lock(&self.shared.credit);
            if let Some(c) = credit.get_mut(&to).filter(|c| c.epoch == epoch) {
                c.acked[0] = c.acked[0].max(hot);
                c.acked[1] = c.acked[1].max(ctrl);
            }
        }
        Ok(())
    }

    pub(crate) fn put(
        &mut self,
        to: Peer,
        kind: Kind,
        to_epoch: u64,
        body: &[u8],
    ) -> Result<(), TransportError> {
        let seq = self.seq.entry(to).or_insert(0);
        *seq += 1;
        let h = Header {
            kind,
            from: self.shared.me,
            epoch: self.shared.epoch,
            to_epoch,
            seq: *seq,
        };
        let bytes = wire::encode(&h, body);
        self.outbox(to, to_epoch)?
            .publisher
            .put(bytes)
            .wait()
            .map_err(|e| TransportError::Send {
                to,
                what: "publishing",
                source: e.to_string().into(),
            })
    }

    /// Sends one message of `kind` to `to`, waiting for room in its inbox.
    fn deliver(&mut self, to: Peer, kind: Kind, body: &[u8]) -> Result<(), TransportError> {
        self.shared.layout.check_route(self.shared.me, to)?;
        self.shared.check_superseded()?;
        let epoch = self.dest_epoch(to)?;
        self.ensure_linked(to, epoch)?;
        let cap = self.cap(to, kind);
        let k = slot(kind);
        let start = Instant::now();
        loop {
            {
                let mut credit = lock(&self.shared.credit);
                let c = credit.entry(to).or_default();
                if c.epoch != epoch {
                    *c = Credit {
                        epoch,
                        ..Credit::default()
                    };
                }
                if c.sent[k].saturating_sub(c.acked[k]) < cap {
                    c.sent[k] += 1;
                    break;
                }
            }
            let waited = start.elapsed();
            if waited >= self.opts.send_timeout {
                return Err(TransportError::ReceiverFull { to, waited });
            }
            // Out of room as far as this sender knows: the receiver may have taken
            // messages it has not acknowledged yet.
            self.ask_credit(to, epoch, self.opts.send_timeout - waited)?;
            let credit = lock(&self.shared.credit);
            let full = credit
                .get(&to)
                .is_some_and(|c| c.sent[k].saturating_sub(c.acked[k]) >= cap);
            if full {
                let left = self.opts.send_timeout.saturating_sub(start.elapsed());
                drop(
                    self.shared
                        .credited
                        .wait_timeout(credit, left.min(Duration::from_millis(10)))
                        .unwrap_or_else(|p| p.into_inner()),
                );
            }
        }
        self.put(to, kind, epoch, body)
    }

    /// Counts a message taken from `from`'s endpoint `epoch`, and acknowledges what was
    /// taken when half the sender's room is used.
    fn took(&mut self, from: Peer, epoch: u64, kind: Kind) {
        let k = slot(kind);
        let threshold = (self.cap(self.shared.me, kind) / 2).max(1);
        let body = {
            let mut taken = lock(&self.shared.taken);
            let t = taken.entry((from, epoch)).or_default();
            t.taken[k] += 1;
            if t.taken[k] - t.acked[k] < threshold {
                return;
            }
            t.acked = t.taken;
            wire::ack_body(t.taken[0], t.taken[1])
        };
        if let Err(e) = self.put(from, Kind::Ack, epoch, &body) {
            tracing::debug!(to = %from, error = %e, "acknowledgement not sent");
        }
    }

    fn take(&mut self, q: Option<Queued>) -> Option<Received> {
        let q = q?;
        let kind = match q.msg {
            Incoming::Hot(_) => Kind::Hot,
            Incoming::Ctrl(_) => Kind::Ctrl,
        };
        self.took(q.from, q.epoch, kind);
        Some(Received {
            from: q.from,
            msg: q.msg,
        })
    }
}

/// What an endpoint knows of the run's peers, from any thread.
#[derive(Clone)]
pub struct LiveHandle {
    shared: Arc<Shared>,
}

impl LiveHandle {
    pub fn state(&self, peer: Peer) -> PeerState {
        lock(&self.shared.live).state(peer)
    }

    /// Waits up to `timeout` for `peer`'s endpoint of `epoch` (or a newer one) to be alive.
    pub fn wait_alive(&self, peer: Peer, epoch: u64, timeout: Duration) -> bool {
        self.shared
            .wait_live(timeout, |live| {
                matches!(live.state(peer), PeerState::Alive(e) if e >= epoch).then_some(())
            })
            .is_some()
    }
}

impl Transport for ZenohTransport {
    fn me(&self) -> Peer {
        self.shared.me
    }

    fn send_hot(&mut self, to: Peer, frame: &HotFrame) -> Result<(), TransportError> {
        self.deliver(to, Kind::Hot, &wire::hot_body(frame))
    }

    fn send_ctrl(&mut self, to: Peer, bytes: &[u8]) -> Result<(), TransportError> {
        let max = self.shared.layout.max_ctrl_bytes;
        if bytes.len() > max {
            return Err(TransportError::MessageTooLarge {
                len: bytes.len(),
                max,
            });
        }
        self.deliver(to, Kind::Ctrl, bytes)
    }

    fn try_recv(&mut self) -> Result<Option<Received>, TransportError> {
        self.shared.check_superseded()?;
        let q = lock(&self.shared.inbox).queue.pop_front();
        Ok(self.take(q))
    }

    fn recv(&mut self, timeout: Duration) -> Result<Option<Received>, TransportError> {
        let deadline = Instant::now().checked_add(timeout);
        let shared = self.shared.clone();
        let mut inbox = lock(&shared.inbox);
        let q = loop {
            drop(inbox);
            shared.check_superseded()?;
            inbox = lock(&shared.inbox);
            if let Some(q) = inbox.queue.pop_front() {
                break Some(q);
            }
            let left = match deadline {
                Some(d) => d.saturating_duration_since(Instant::now()),
                None => Duration::from_secs(3600),
            };
            if left.is_zero() {
                break None;
            }
            inbox = shared
                .arrived
                .wait_timeout(inbox, left)
                .unwrap_or_else(|p| p.into_inner())
                .0;
        };
        drop(inbox);
        Ok(self.take(q))
    }

    fn wait_connected(&mut self, to: Peer, timeout: Duration) -> Result<bool, TransportError> {
        self.shared.layout.check_route(self.shared.me, to)?;
        Ok(self.live_handle().wait_alive(to, 0, timeout))
    }

    fn peer_alive(&self, peer: Peer) -> Result<bool, TransportError> {
        if !self.shared.layout.contains(peer) {
            return Err(TransportError::UnknownPeer { peer });
        }
        Ok(matches!(self.peer_state(peer), PeerState::Alive(_)))
    }

    /// A peer that went away is taken for one not seen yet: a send to it waits (up to the
    /// connect grace) for its next endpoint.
    fn clear_dead_peers(&mut self) -> Result<(), TransportError> {
        lock(&self.shared.live).forget_gone();
        Ok(())
    }
}

impl StateBroadcast for ZenohTransport {
    fn publish_state(&mut self, bytes: &[u8]) -> Result<(), TransportError> {
        let Some(publisher) = &self.state_pub else {
            return Err(TransportError::WrongRole {
                peer: self.shared.me,
                op: "publish_state",
            });
        };
        let max = self.shared.layout.max_ctrl_bytes;
        if bytes.len() > max {
            return Err(TransportError::MessageTooLarge {
                len: bytes.len(),
                max,
            });
        }
        *lock(&self.last_state) = Some(bytes.to_vec());
        publisher
            .put(bytes.to_vec())
            .wait()
            .map_err(|e| TransportError::Send {
                to: Peer::World,
                what: "publishing the state",
                source: e.to_string().into(),
            })
    }
}

impl Drop for ZenohTransport {
    fn drop(&mut self) {
        // The token first, so that the others see this endpoint gone even before the
        // session's links close.
        if let Some(t) = self.token.take() {
            if let Err(e) = t.undeclare().wait() {
                tracing::debug!(error = %e, "liveliness token not undeclared");
            }
        }
        if let Err(e) = self.session.close().wait() {
            tracing::debug!(error = %e, "zenoh session not closed cleanly");
        }
    }
}
