//! One participant's endpoint on the iceoryx2 backend ([`IpcTransport`]): its node,
//! inbox, outboxes and, for the world, the state broadcast; the [`Transport`] and
//! [`StateBroadcast`] of `shared` on top of them.
//!
//! # Threads
//!
//! `IpcTransport<service::Ipc>` (the default: iceoryx2's `ipc` service with
//! futex events, see [`crate::service`]) is `!Send`: its ports use a
//! single-threaded reference count. Keep it on the thread that
//! opened it. [`IpcTransportThreadsafe`] (`service::IpcThreadsafe`, mutex
//! protected ports) is `Send` and talks to the same services, e.g. for a tokio
//! based process that needs to move the endpoint into `spawn_blocking`.

use std::time::{Duration, Instant};

use iceoryx2::config::Config;
use iceoryx2::node::NodeWaitFailure;
use iceoryx2::prelude::*;
use shared::transport::{
    deadline_after, remaining, remaining_at, HotFrame, Peer, Received, StateBroadcast, SwarmLayout,
    Transport, TransportError,
};

use crate::config::{run_config, IpcOptions};
use crate::header::{code_peer, encode_hot, peer_slot, FLAG_HOT, FLAG_PROBE_ACK};
use crate::inbox::{Inbox, Internal, Pending};
use crate::nodes::{any_alive_node, cleanup_dead_nodes};
use crate::open::{create_node, open_deadline, open_inbox_services, InboxServices};
use crate::outbox::Outbox;
use crate::service;
use crate::state::StateOutbox;

/// The thread-safe variant of the iceoryx2 backend (`Send`).
pub type IpcTransportThreadsafe = IpcTransport<service::IpcThreadsafe>;

/// With `HandleTerminationRequests`, the longest a blocked `recv` goes
/// without checking for a caught SIGINT/SIGTERM.
const TERMINATION_POLL: Duration = Duration::from_millis(100);
/// With `HandleTerminationRequests`, how often a `recv` that keeps finding messages looks
/// at the termination flag (each look takes iceoryx2's signal-handler mutex twice): at
/// most this long after a signal, well within [`TERMINATION_POLL`].
const TERMINATION_CHECK_EVERY: Duration = Duration::from_millis(10);

/// One participant's endpoint on the iceoryx2 backend. See the crate docs.
///
/// `IpcTransport` (default `S = service::Ipc`) is `!Send`.
pub struct IpcTransport<S: Service = service::Ipc> {
    me: Peer,
    layout: SwarmLayout,
    linger: Duration,
    closed: bool,
    /// When a `recv` that finds messages looks at the termination flag next.
    next_termination_check: Instant,
    inbox: Inbox<S>,
    /// By [`peer_slot`]: `Some` for every peer this endpoint sends to (with
    /// [`IpcOptions::lazy_outboxes`], once it first sent there).
    outboxes: Vec<Option<Outbox<S>>>,
    /// For the outboxes opened later ([`IpcOptions::lazy_outboxes`]).
    options: IpcOptions,
    state: Option<StateOutbox<S>>,
    _inbox: InboxServices<S>,
    // dropped last
    node: Node<S>,
}

impl<S: Service> std::fmt::Debug for IpcTransport<S> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("IpcTransport")
            .field("me", &self.me)
            .field("run_id", &self.layout.run_id)
            .field("queued", &self.inbox.queued())
            .finish_non_exhaustive()
    }
}

impl<S: Service> Drop for IpcTransport<S> {
    fn drop(&mut self) {
        if !self.closed && !self.linger.is_zero() {
            if let Err(e) = self.close(self.linger) {
                tracing::debug!(error = %e, "close on drop failed");
            }
        }
    }
}

impl<S: Service> IpcTransport<S> {
    /// Opens `me`'s inbox and outboxes to every peer `me` talks to (eagerly, so
    /// that all shared memory is set up and every failure surfaces here; with
    /// [`IpcOptions::lazy_outboxes`] each outbox at its first use).
    /// Safe to call from all processes of a run at the same time.
    pub fn open(
        layout: &SwarmLayout,
        me: Peer,
        options: &IpcOptions,
    ) -> Result<Self, TransportError> {
        layout.validate()?;
        if !layout.contains(me) {
            return Err(TransportError::UnknownPeer { peer: me });
        }
        let config = run_config(layout, options)?;
        Self::open_inner(layout, me, options, &config)
    }

    fn open_inner(
        layout: &SwarmLayout,
        me: Peer,
        options: &IpcOptions,
        config: &Config,
    ) -> Result<Self, TransportError> {
        let deadline = open_deadline(options);
        let node = create_node::<S>(&me.name(), config, options)?;
        if options.signal_handling == SignalHandlingMode::HandleTerminationRequests {
            // iceoryx2 installs its capture handlers lazily, on the first
            // termination check: do it now, not in the middle of a run.
            if let Err(NodeWaitFailure::TerminationRequest) = node.wait(Duration::ZERO) {
                return Err(TransportError::TerminationRequested);
            }
        }

        let services = open_inbox_services(&node, layout, me, None, deadline)?;
        let inbox = Inbox::open(&services, me, layout.agents)?;
        let mut outboxes: Vec<Option<Outbox<S>>> =
            (0..layout.agents as usize + 2).map(|_| None).collect();
        let eager = if options.lazy_outboxes {
            Vec::new()
        } else {
            layout.destinations(me)
        };
        for to in eager {
            let outbox = Outbox::open(&node, layout, me, to, options, deadline)?;
            let slot =
                peer_slot(layout.agents, to).ok_or(TransportError::UnknownPeer { peer: to })?;
            outboxes[slot] = Some(outbox);
        }
        let state = if me == Peer::World {
            Some(StateOutbox::open(&node, layout, deadline)?)
        } else {
            None
        };

        tracing::debug!(peer = %me, run = %layout.run_id, "ipc transport open");
        Ok(Self {
            me,
            layout: layout.clone(),
            linger: options.linger,
            closed: false,
            next_termination_check: Instant::now(),
            inbox,
            outboxes,
            options: options.clone(),
            state,
            _inbox: services,
            node,
        })
    }

    pub fn layout(&self) -> &SwarmLayout {
        &self.layout
    }

    /// The iceoryx2 config this endpoint uses (the run's namespace).
    pub fn config(&self) -> &Config {
        self.node.config()
    }

    /// The outbox to `to`, if this endpoint sends there.
    fn outbox_ref(&self, to: Peer) -> Option<&Outbox<S>> {
        let slot = peer_slot(self.layout.agents, to)?;
        self.outboxes[slot].as_ref()
    }

    fn outbox_mut(&mut self, to: Peer) -> Option<&mut Outbox<S>> {
        let slot = peer_slot(self.layout.agents, to)?;
        self.outboxes[slot].as_mut()
    }

    /// The outbox to `to`, or why there is none. (Outboxes exist for exactly the
    /// layout's destinations of `me`, every one of them a route `check_route` allows;
    /// with [`IpcOptions::lazy_outboxes`] one is opened here at its first use.)
    fn outbox(&mut self, to: Peer) -> Result<&mut Outbox<S>, TransportError> {
        if self.outbox_ref(to).is_none() {
            self.layout.check_route(self.me, to)?;
            let slot = peer_slot(self.layout.agents, to)
                .filter(|_| self.options.lazy_outboxes)
                .ok_or(TransportError::UnknownPeer { peer: to })?;
            let deadline = open_deadline(&self.options);
            let ob = Outbox::open(
                &self.node,
                &self.layout,
                self.me,
                to,
                &self.options,
                deadline,
            )?;
            self.outboxes[slot] = Some(ob);
        }
        Ok(self.outbox_mut(to).expect("looked up or opened above"))
    }

    /// Sends `bytes` to `to` with header flags `flags`.
    fn send_flagged(&mut self, to: Peer, flags: u32, bytes: &[u8]) -> Result<(), TransportError> {
        self.outbox(to)?.send(flags, bytes)
    }

    /// After the first delivery to `to`, asks it to confirm its connection.
    #[inline]
    fn probe_once(&mut self, to: Peer) {
        if let Some(ob) = self.outbox_mut(to) {
            ob.probe_once();
        }
    }

    /// Handles transport-internal messages found by a drain.
    fn handle_internal(&mut self, Internal { probes, acks }: Internal) {
        for code in acks {
            if let Some(ob) = self.outbox_mut(code_peer(code)) {
                ob.confirmed = true;
            }
        }
        if probes.is_empty() {
            return;
        }
        // Connect to every port registered so far (the prober's port was
        // registered before it sent the probe), then answer.
        self.inbox.update_connections();
        for code in probes {
            let peer = code_peer(code);
            // (a lazy endpoint opens the outbox to answer: the prober waits for it)
            let ob = match self.outbox(peer) {
                Ok(ob) => ob,
                Err(e) => {
                    tracing::debug!(peer = %peer, error = %e, "probe from a peer we cannot answer");
                    continue;
                }
            };
            if let Err(e) = ob.send(FLAG_PROBE_ACK, &[]) {
                tracing::debug!(peer = %peer, error = %e, "probe answer not sent");
            }
        }
    }

    /// Makes sure everything sent so far stays receivable after this endpoint
    /// is gone: waits (receiving meanwhile, at most `linger`) until every live
    /// peer we delivered to has confirmed it is connected to our ports.
    /// Returns whether all confirmed. Messages received meanwhile stay queued.
    /// Called by `Drop` with [`IpcOptions::linger`].
    pub fn close(&mut self, linger: Duration) -> Result<bool, TransportError> {
        self.closed = true;
        let deadline = deadline_after(linger);
        let pending = |t: &Self| -> Vec<Peer> {
            t.outboxes
                .iter()
                .flatten()
                .filter(|ob| ob.unconfirmed() && ob.peer_connected())
                .map(|ob| ob.to)
                .collect()
        };
        for peer in pending(self) {
            self.probe_once(peer);
        }
        loop {
            let waiting = pending(self);
            if waiting.is_empty() {
                return Ok(true);
            }
            let left = remaining(deadline);
            if left.is_zero() {
                tracing::debug!(?waiting, "closing without confirmation from these peers");
                return Ok(false);
            }
            self.inbox.wait(left.min(Duration::from_millis(10)))?;
            self.drain(Pending::ALL)?;
        }
    }

    /// Whether `peer`'s endpoint is currently open (its inbox subscribers and
    /// listener exist). Cheap: reads the services' dynamic configs.
    pub fn peer_connected(&mut self, peer: Peer) -> Result<bool, TransportError> {
        Ok(self.outbox(peer)?.peer_connected())
    }

    /// Copies everything delivered so far out of the subscribers `pending` names
    /// (releasing the shared-memory samples at once) into the inbox's queue, restoring
    /// per-sender order, and handles the transport's own messages among them.
    fn drain(&mut self, pending: Pending) -> Result<(), TransportError> {
        let internal = self.inbox.drain(pending)?;
        if !internal.is_empty() {
            self.handle_internal(internal);
        }
        Ok(())
    }

    fn check_termination(&self) -> Result<(), TransportError> {
        match self.node.wait(Duration::ZERO) {
            Err(NodeWaitFailure::TerminationRequest) => Err(TransportError::TerminationRequested),
            _ => Ok(()),
        }
    }

    /// Hands the newest state to watchers that connected since the last publish
    /// (history), without waiting for the next publish (the world's endpoint only).
    fn connect_state_watchers(&self) {
        if let Some(st) = &self.state {
            st.connect_watchers();
        }
    }
}

impl<S: Service> Transport for IpcTransport<S> {
    fn me(&self) -> Peer {
        self.me
    }

    fn send_hot(&mut self, to: Peer, frame: &HotFrame) -> Result<(), TransportError> {
        self.send_flagged(to, FLAG_HOT, &encode_hot(frame))?;
        self.probe_once(to);
        Ok(())
    }

    fn send_ctrl(&mut self, to: Peer, bytes: &[u8]) -> Result<(), TransportError> {
        let max = self.layout.max_ctrl_bytes;
        if bytes.len() > max {
            return Err(TransportError::MessageTooLarge {
                len: bytes.len(),
                max,
            });
        }
        self.send_flagged(to, 0, bytes)?;
        self.probe_once(to);
        Ok(())
    }

    /// Consumes the pending wake-up events, then drains the subscriber whatever the
    /// events named (a poll is no hot path; it finds what a lost notification left).
    fn try_recv(&mut self) -> Result<Option<Received>, TransportError> {
        if let Some(m) = self.inbox.pop() {
            return Ok(Some(m));
        }
        self.connect_state_watchers();
        self.inbox.consume_wakeups()?;
        self.drain(Pending::ALL)?;
        Ok(self.inbox.pop())
    }

    fn recv(&mut self, timeout: Duration) -> Result<Option<Received>, TransportError> {
        // Messages queued by an earlier drain first.
        if let Some(m) = self.inbox.pop() {
            return Ok(Some(m));
        }
        self.connect_state_watchers();
        // Consume the pending wake-up events, then take as many messages as they
        // count (every sender notifies after its message is in our subscriber; see
        // [`Pending`]): a message whose event comes after the
        // consume leaves a pending event, so the wait below returns at once.
        // Consuming first, then draining, is what makes skipping the drain safe: in a
        // request/response pattern the answer is usually not there yet, and a drain
        // without an event would look at every sender's connection for nothing
        // (iceoryx2's receive scans all of them). A wait that ends without an event
        // (its slice is over, or a signal interrupted it) drains the subscriber
        // fully, so even a message whose notification was lost is found within a
        // slice. The clock is read once per wait, not before a message found without
        // one: the deadline counts from the first wait (a drain's microseconds later
        // than the call).
        let mut pending = self.inbox.consume_wakeups()?;
        let handle_signals =
            self.node.signal_handling_mode() == SignalHandlingMode::HandleTerminationRequests;
        let mut force_termination_check = false;
        let mut deadline = None;
        let mut drained_all = false;
        loop {
            if pending.any() {
                drained_all |= pending == Pending::ALL;
                self.drain(pending)?;
                if let Some(m) = self.inbox.pop() {
                    return Ok(Some(m));
                }
            }
            let now = Instant::now();
            let deadline = *deadline.get_or_insert_with(|| now.checked_add(timeout));
            if handle_signals && (force_termination_check || now >= self.next_termination_check) {
                self.next_termination_check = now + TERMINATION_CHECK_EVERY;
                self.check_termination()?;
            }
            let left = remaining_at(deadline, now);
            if left.is_zero() {
                if drained_all {
                    return Ok(None);
                }
                // Time is up (or was zero): one full look before saying "nothing".
                pending = Pending::ALL;
                continue;
            }
            let slice = if handle_signals {
                // The signal may hit another thread and not interrupt this
                // wait: look at the termination flag at least this often.
                left.min(TERMINATION_POLL)
            } else {
                left
            };
            // (no event, or a signal interrupted the wait: `wait` names nothing)
            pending = self.inbox.wait(slice)?;
            if pending.any() {
                force_termination_check = false;
            } else {
                pending = Pending::ALL;
                force_termination_check = true;
            }
        }
    }

    /// Polls the peer's services' dynamic configs (subscribers and listener
    /// present) every 0.5–20 ms.
    fn wait_connected(&mut self, to: Peer, timeout: Duration) -> Result<bool, TransportError> {
        self.layout.check_route(self.me, to)?;
        let deadline = deadline_after(timeout);
        let mut nap = Duration::from_micros(500);
        loop {
            if self.peer_connected(to)? {
                return Ok(true);
            }
            let left = remaining(deadline);
            if left.is_zero() {
                return Ok(false);
            }
            std::thread::sleep(nap.min(left));
            nap = (nap * 2).min(Duration::from_millis(20));
        }
    }

    /// Whether a live iceoryx2 node named after `peer` exists in this run
    /// (false if it never started, exited, or was killed).
    fn peer_alive(&self, peer: Peer) -> Result<bool, TransportError> {
        // Stops at the first live node of that name, and copies no names (idle
        // agents call this every few hundred ms; a run has N + 2 nodes).
        let name = peer.name();
        any_alive_node::<S>(self.node.config(), |d| {
            d.is_some_and(|d| d.name().as_str() == name)
        })
    }

    fn clear_dead_peers(&mut self) -> Result<(), TransportError> {
        let report = cleanup_dead_nodes(&self.layout)?;
        tracing::debug!(?report, "dead nodes cleaned up");
        Ok(())
    }
}

impl<S: Service> StateBroadcast for IpcTransport<S> {
    fn has_watchers(&self) -> bool {
        self.state.as_ref().is_some_and(StateOutbox::has_watchers)
    }

    fn publish_state(&mut self, bytes: &[u8]) -> Result<(), TransportError> {
        let max = self.layout.max_ctrl_bytes;
        if bytes.len() > max {
            return Err(TransportError::MessageTooLarge {
                len: bytes.len(),
                max,
            });
        }
        let me = self.me;
        let st = self.state.as_mut().ok_or(TransportError::WrongRole {
            peer: me,
            op: "publish_state",
        })?;
        st.publish(me, bytes)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::run_prefix;
    use crate::files::{remove_run_resources, run_resources};
    use crate::nodes::{dead_nodes, list_nodes, CleanupReport};
    use crate::state::StateWatcher;
    use shared::transport::{unique_run_id, Incoming, StateObserver};
    use std::path::Path;

    fn layout(tag: &str, agents: u32, max_ctrl: usize) -> SwarmLayout {
        SwarmLayout::new(unique_run_id(tag), agents, max_ctrl)
    }

    /// Declared right after the layout, so it is dropped after every endpoint
    /// of the test: deletes the run's persistent leftovers (global_mgmt).
    struct Cleanup(SwarmLayout);

    impl Drop for Cleanup {
        fn drop(&mut self) {
            if let Err(e) = remove_run_resources(&self.0) {
                eprintln!("cleanup of {} failed: {e}", self.0.run_id);
            }
        }
    }

    use shared::transport::contract::frame;

    fn open(l: &SwarmLayout, me: Peer) -> IpcTransport {
        IpcTransport::open(l, me, &IpcOptions::default()).expect("open")
    }

    /// The iceoryx2 backend under the transport contract.
    #[derive(Clone)]
    struct IpcFabric {
        layout: SwarmLayout,
        options: IpcOptions,
    }

    impl shared::transport::contract::Fabric for IpcFabric {
        const SHARED_ROOM: bool = true;
        type T = IpcTransport;
        type W = StateWatcher;
        type Guard = Cleanup;

        fn new(layout: &SwarmLayout, send_timeout: Duration) -> (Self, Cleanup) {
            let options = IpcOptions {
                send_timeout,
                ..IpcOptions::default()
            };
            let f = IpcFabric {
                layout: layout.clone(),
                options,
            };
            (f, Cleanup(layout.clone()))
        }

        fn open(&self, me: Peer) -> Result<IpcTransport, TransportError> {
            IpcTransport::open(&self.layout, me, &self.options)
        }

        fn watch(&self) -> Result<StateWatcher, TransportError> {
            static WATCHERS: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
            let tag = WATCHERS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            StateWatcher::open(&self.layout, &tag.to_string(), &self.options)
        }
    }

    mod contract {
        shared::contract_tests!(super::IpcFabric, shared::transport::unique_run_id);
    }

    #[test]
    fn long_run_ids_work() {
        // the longest prefix must still give valid event socket paths
        let l = SwarmLayout::new(
            format!(
                "{}-{}",
                "long-run-id/".repeat(20),
                unique_run_id("ipc-long")
            ),
            1,
            64,
        );
        let _cleanup_l = Cleanup(l.clone());
        let mut world = open(&l, Peer::World);
        let mut agent = open(&l, Peer::Agent(0));
        agent.send_ctrl(Peer::World, b"hi").unwrap();
        assert_eq!(
            world.recv(Duration::from_secs(1)).unwrap().map(|r| r.msg),
            Some(Incoming::Ctrl(b"hi".to_vec()))
        );
    }

    #[test]
    fn threadsafe_variant_is_send_and_interoperates() {
        fn assert_send<T: Send>() {}
        assert_send::<IpcTransportThreadsafe>();
        let l = layout("ipc-ts", 1, 128);
        let _cleanup_l = Cleanup(l.clone());
        let mut world: IpcTransportThreadsafe =
            IpcTransport::open(&l, Peer::World, &IpcOptions::default()).unwrap();
        let mut agent = open(&l, Peer::Agent(0));
        let t = std::thread::spawn(move || {
            let m = world.recv(Duration::from_secs(5)).unwrap().map(|r| r.msg);
            world.send_hot(Peer::Agent(0), &frame(2)).unwrap();
            m
        });
        agent.send_hot(Peer::World, &frame(1)).unwrap();
        assert_eq!(t.join().unwrap(), Some(Incoming::Hot(frame(1))));
        assert_eq!(
            agent.recv(Duration::from_secs(5)).unwrap().map(|r| r.msg),
            Some(Incoming::Hot(frame(2)))
        );
    }

    #[test]
    fn message_sent_right_before_exit_is_not_lost() {
        // Without the close-time confirmation the sample of a publisher that
        // is dropped before the receiver connected to it vanishes.
        for _ in 0..20 {
            let l = layout("ipc-exit", 1, 128);
            let _cleanup_l = Cleanup(l.clone());
            let mut world = open(&l, Peer::World);
            let l2 = l.clone();
            let t = std::thread::spawn(move || {
                let mut agent = open(&l2, Peer::Agent(0));
                agent.send_ctrl(Peer::World, b"last words").unwrap();
                agent.send_hot(Peer::World, &frame(9)).unwrap();
            });
            assert_eq!(
                world.recv(Duration::from_secs(5)).unwrap().map(|r| r.msg),
                Some(Incoming::Ctrl(b"last words".to_vec()))
            );
            assert_eq!(
                world.recv(Duration::from_secs(5)).unwrap().map(|r| r.msg),
                Some(Incoming::Hot(frame(9)))
            );
            t.join().unwrap();
        }
    }

    /// `peer_connected` (iceoryx2 only): the peer's inbox services have their
    /// subscribers and listener (the contract's `absent_and_gone_peers` covers the rest).
    #[test]
    fn peer_connected_follows_the_inbox() {
        let l = layout("ipc-connected", 1, 128);
        let _cleanup_l = Cleanup(l.clone());
        let mut world = open(&l, Peer::World);
        assert!(!world.peer_connected(Peer::Agent(0)).unwrap());
        let agent = open(&l, Peer::Agent(0));
        assert!(world.peer_connected(Peer::Agent(0)).unwrap());
        drop(agent);
        assert!(!world.peer_connected(Peer::Agent(0)).unwrap());
    }

    /// A lazy endpoint opens an outbox at its first use: none at open, then the one it
    /// sent to, and messages go both ways as with eager outboxes (probes answered too).
    #[test]
    fn lazy_outboxes_open_at_their_first_send() {
        let l = layout("ipc-lazy", 3, 128);
        let _cleanup_l = Cleanup(l.clone());
        let lazy = IpcOptions {
            lazy_outboxes: true,
            ..IpcOptions::default()
        };
        let mut coord: IpcTransport = IpcTransport::open(&l, Peer::Coordinator, &lazy).unwrap();
        assert_eq!(coord.outboxes.iter().flatten().count(), 0);
        let mut agent = open(&l, Peer::Agent(1));
        agent.send_ctrl(Peer::Coordinator, b"hello").unwrap();
        let got = coord
            .recv(Duration::from_secs(5))
            .unwrap()
            .expect("the agent's hello");
        assert_eq!(
            (got.from, got.msg),
            (Peer::Agent(1), Incoming::Ctrl(b"hello".to_vec()))
        );
        coord.send_ctrl(Peer::Agent(1), b"welcome").unwrap();
        assert_eq!(coord.outboxes.iter().flatten().count(), 1);
        let got = agent.recv(Duration::from_secs(5)).unwrap().map(|r| r.msg);
        assert_eq!(got, Some(Incoming::Ctrl(b"welcome".to_vec())));
        assert!(!coord.peer_connected(Peer::Agent(2)).unwrap());
        assert_eq!(coord.outboxes.iter().flatten().count(), 2);
        assert!(
            coord.send_ctrl(Peer::Agent(7), b"x").is_err(),
            "not in the layout"
        );
    }

    /// A receiver that opened but never received (its subscriber is not connected to the
    /// sender yet: iceoryx2 then drops instead of applying backpressure) is full after as
    /// many frames as a connected one (the contract runs the connected case).
    #[test]
    fn full_inbox_refuses_after_send_timeout_before_the_first_receive() {
        shared::transport::contract::full_inbox::<IpcFabric>(
            shared::transport::unique_run_id,
            false,
        );
    }

    #[test]
    fn runs_are_isolated() {
        let a = layout("ipc-iso-a", 1, 128);
        let _cleanup_a = Cleanup(a.clone());
        let b = layout("ipc-iso-b", 1, 128);
        let _cleanup_b = Cleanup(b.clone());
        let mut world_b = open(&b, Peer::World);
        let mut agent_a = open(&a, Peer::Agent(0));
        // run A has no world: B's world must not be reachable from A
        assert!(matches!(
            agent_a.send_hot(Peer::World, &frame(1)),
            Err(TransportError::NotConnected { .. })
        ));
        let mut world_a = open(&a, Peer::World);
        agent_a.send_hot(Peer::World, &frame(2)).unwrap();
        assert_eq!(
            world_a.recv(Duration::from_secs(1)).unwrap().map(|r| r.msg),
            Some(Incoming::Hot(frame(2)))
        );
        assert_eq!(world_b.recv(Duration::from_millis(50)).unwrap(), None);
        let names = |l: &SwarmLayout| {
            let mut v: Vec<String> = list_nodes(l).unwrap().into_iter().map(|n| n.name).collect();
            v.sort();
            v
        };
        assert_eq!(names(&a), vec!["agent-0".to_string(), "world".to_string()]);
        assert_eq!(names(&b), vec!["world".to_string()]);
        assert_ne!(run_prefix(&a.run_id), run_prefix(&b.run_id));
    }

    #[test]
    fn nothing_left_after_drop() {
        let l = layout("ipc-cleanup", 2, 8192);
        let _cleanup_l = Cleanup(l.clone());
        assert!(run_resources(&l).unwrap().is_empty());
        {
            let mut world = open(&l, Peer::World);
            let mut coord = open(&l, Peer::Coordinator);
            let mut a0 = open(&l, Peer::Agent(0));
            let _a1 = open(&l, Peer::Agent(1));
            assert!(!world.has_watchers(), "nobody watches yet");
            let mut w =
                StateWatcher::<service::Ipc>::open(&l, "x", &IpcOptions::default()).unwrap();
            a0.send_ctrl(Peer::World, &[1; 8000]).unwrap();
            coord.send_hot(Peer::Agent(0), &frame(1)).unwrap();
            assert!(world.has_watchers(), "the watcher is subscribed");
            world.publish_state(b"state").unwrap();
            assert!(world.recv(Duration::from_secs(1)).unwrap().is_some());
            assert!(a0.recv(Duration::from_secs(1)).unwrap().is_some());
            assert!(w.next(Duration::from_secs(1)).unwrap().is_some());
            let during = run_resources(&l).unwrap();
            let root = run_config(&l, &IpcOptions::default())
                .unwrap()
                .global
                .root_path()
                .to_string();
            assert!(during
                .iter()
                .any(|p| p.parent() == Some(Path::new("/dev/shm"))));
            assert!(
                during.iter().any(|p| p.starts_with(&root)),
                "nothing below {root}"
            );
            assert!(matches!(
                remove_run_resources(&l),
                Err(TransportError::RunActive { .. })
            ));
        }
        assert_only_global_mgmt_left(&l);
    }

    /// iceoryx2 keeps one persistent segment per prefix (the node-id counter,
    /// `<prefix><hash>_node.<version>.global_mgmt`) forever; everything else
    /// must be gone once every endpoint is dropped. remove_run_resources
    /// deletes the segment.
    fn assert_only_global_mgmt_left(l: &SwarmLayout) {
        let left = run_resources(l).unwrap();
        assert!(
            left.iter()
                .all(|p| p.to_string_lossy().ends_with(".global_mgmt"))
                && left.len() <= 1,
            "left behind: {left:?}"
        );
        assert_eq!(remove_run_resources(l).unwrap(), left.len());
        let left = run_resources(l).unwrap();
        assert!(
            left.is_empty(),
            "left behind after remove_run_resources: {left:?}"
        );
    }

    /// Handler address of `sig` (first word of `struct sigaction` on Linux).
    #[cfg(target_os = "linux")]
    fn signal_handler(sig: i32) -> usize {
        #[repr(C, align(16))]
        struct SigAction([u8; 256]); // larger than struct sigaction on any Linux ABI
        extern "C" {
            fn sigaction(signum: i32, act: *const SigAction, old: *mut SigAction) -> i32;
        }
        let mut old = SigAction([0; 256]);
        // SAFETY: query only (act = NULL); `old` is big enough.
        assert_eq!(unsafe { sigaction(sig, std::ptr::null(), &mut old) }, 0);
        usize::from_ne_bytes(old.0[..8].try_into().unwrap())
    }

    #[cfg(target_os = "linux")]
    #[test]
    fn no_signal_handlers_installed_by_default() {
        let l = layout("ipc-signals", 1, 128);
        let _cleanup_l = Cleanup(l.clone());
        let mut world = open(&l, Peer::World);
        let mut agent = open(&l, Peer::Agent(0));
        agent.send_ctrl(Peer::World, b"x").unwrap();
        world.recv(Duration::from_millis(10)).unwrap();
        let mut w = StateWatcher::<service::Ipc>::open(&l, "s", &IpcOptions::default()).unwrap();
        world.publish_state(b"s").unwrap();
        w.next(Duration::from_millis(10)).unwrap();
        // SIGINT = 2, SIGTERM = 15: still SIG_DFL (0)
        assert_eq!(signal_handler(2), 0);
        assert_eq!(signal_handler(15), 0);
    }

    const CHILD_ENV: &str = "RLSWARM_IPC_TEST_CHILD_RUN";
    const CHILD_MODE_ENV: &str = "RLSWARM_IPC_TEST_CHILD_MODE";
    const CHILD_BURST_ENV: &str = "RLSWARM_IPC_TEST_CHILD_BURST";

    /// Not a test on its own: the child process of the tests below. Opens
    /// agent 0, says "up", then blocks in recv until killed or terminated.
    #[test]
    #[ignore]
    fn child_agent() {
        let Ok(run) = std::env::var(CHILD_ENV) else {
            return;
        };
        let handle = std::env::var(CHILD_MODE_ENV).is_ok_and(|m| m == "handle-signals");
        let opts = IpcOptions {
            signal_handling: if handle {
                SignalHandlingMode::HandleTerminationRequests
            } else {
                SignalHandlingMode::Disabled
            },
            ..IpcOptions::default()
        };
        if let Ok(spec) = std::env::var(CHILD_BURST_ENV) {
            // concurrent start-up: "<index>/<agents>"
            let (i, n) = spec.split_once('/').unwrap();
            let (i, n): (u32, u32) = (i.parse().unwrap(), n.parse().unwrap());
            let l = SwarmLayout::new(run, n, 4096);
            let mut agent = IpcTransport::<service::Ipc>::open(&l, Peer::Agent(i), &opts).unwrap();
            for to in [Peer::World, Peer::Coordinator] {
                assert!(agent.wait_connected(to, Duration::from_secs(30)).unwrap());
                agent.send_ctrl(to, &i.to_le_bytes()).unwrap();
            }
            // wait for the world's go, answer with a hot frame
            match agent.recv(Duration::from_secs(30)).unwrap().map(|r| r.msg) {
                Some(Incoming::Ctrl(b)) if b == b"go" => {}
                other => panic!("agent {i}: {other:?}"),
            }
            agent
                .send_hot(
                    Peer::World,
                    &HotFrame {
                        module: i,
                        ..HotFrame::default()
                    },
                )
                .unwrap();
            return;
        }
        let l = SwarmLayout::new(run, 1, 4096);
        let mut agent = IpcTransport::<service::Ipc>::open(&l, Peer::Agent(0), &opts).unwrap();
        agent.send_ctrl(Peer::World, b"up").unwrap();
        loop {
            match agent.recv(Duration::from_secs(60)) {
                Err(TransportError::TerminationRequested) => {
                    agent.send_ctrl(Peer::World, b"terminated").unwrap();
                    return;
                }
                Err(e) => panic!("{e}"),
                Ok(_) => {}
            }
        }
    }

    /// Kills the child when the test fails (an orphan would keep the test
    /// runner's output pipe open).
    struct Child(std::process::Child);

    impl Drop for Child {
        fn drop(&mut self) {
            if let Ok(None) = self.0.try_wait() {
                let _ = self.0.kill();
                let _ = self.0.wait();
            }
        }
    }

    impl std::ops::Deref for Child {
        type Target = std::process::Child;
        fn deref(&self) -> &Self::Target {
            &self.0
        }
    }

    impl std::ops::DerefMut for Child {
        fn deref_mut(&mut self) -> &mut Self::Target {
            &mut self.0
        }
    }

    fn spawn_child(l: &SwarmLayout, mode: &str) -> Child {
        Child(
            std::process::Command::new(std::env::current_exe().unwrap())
                .args([
                    "--ignored",
                    "--exact",
                    "endpoint::tests::child_agent",
                    "--nocapture",
                ])
                .env(CHILD_ENV, &l.run_id)
                .env(CHILD_MODE_ENV, mode)
                .stdout(std::process::Stdio::null())
                .spawn()
                .unwrap(),
        )
    }

    #[test]
    fn many_processes_start_at_once() {
        const N: u32 = 12;
        let l = layout("ipc-burst", N, 4096);
        let _cleanup_l = Cleanup(l.clone());
        // all agents, the world and the coordinator open at the same time
        let children: Vec<Child> = (0..N)
            .map(|i| {
                Child(
                    std::process::Command::new(std::env::current_exe().unwrap())
                        .args(["--ignored", "--exact", "endpoint::tests::child_agent"])
                        .env(CHILD_ENV, &l.run_id)
                        .env(CHILD_BURST_ENV, format!("{i}/{N}"))
                        .stdout(std::process::Stdio::null())
                        .spawn()
                        .unwrap(),
                )
            })
            .collect();
        let lc = l.clone();
        let coordinator = std::thread::spawn(move || {
            let mut c = open(&lc, Peer::Coordinator);
            let mut seen = std::collections::BTreeSet::new();
            while seen.len() < N as usize {
                match c.recv(Duration::from_secs(30)).unwrap().map(|r| r.msg) {
                    Some(Incoming::Ctrl(b)) => {
                        seen.insert(u32::from_le_bytes(b[..4].try_into().unwrap()))
                    }
                    other => panic!("coordinator got {other:?}, has {seen:?}"),
                };
            }
            seen.len()
        });
        let mut world = open(&l, Peer::World);
        let mut ups = 0;
        while ups < N {
            match world.recv(Duration::from_secs(30)).unwrap().map(|r| r.msg) {
                Some(Incoming::Ctrl(_)) => ups += 1,
                other => panic!("world: {other:?}"),
            }
        }
        for i in 0..N {
            world.send_ctrl(Peer::Agent(i), b"go").unwrap();
        }
        let mut modules = std::collections::BTreeSet::new();
        while modules.len() < N as usize {
            match world.recv(Duration::from_secs(30)).unwrap().map(|r| r.msg) {
                Some(Incoming::Hot(f)) => modules.insert(f.module),
                other => panic!("world: {other:?}"),
            };
        }
        assert_eq!(coordinator.join().unwrap(), N as usize);
        for mut c in children {
            assert!(c.wait().unwrap().success());
        }
        assert!(dead_nodes(&l).unwrap().is_empty());
    }

    fn send_signal(child: &Child, sig: &str) {
        let ok = std::process::Command::new("kill")
            .args([sig, &child.id().to_string()])
            .status()
            .unwrap()
            .success();
        assert!(ok);
    }

    #[test]
    fn sigterm_with_and_without_iceoryx2_signal_handling() {
        use std::os::unix::process::ExitStatusExt;
        let l = layout("ipc-sigterm", 1, 4096);
        let _cleanup_l = Cleanup(l.clone());
        let mut world = open(&l, Peer::World);
        // HandleTerminationRequests: recv reports the request, the child exits cleanly
        let mut child = spawn_child(&l, "handle-signals");
        assert_eq!(
            world.recv(Duration::from_secs(30)).unwrap().map(|r| r.msg),
            Some(Incoming::Ctrl(b"up".to_vec()))
        );
        send_signal(&child, "-TERM");
        assert_eq!(
            world.recv(Duration::from_secs(10)).unwrap().map(|r| r.msg),
            Some(Incoming::Ctrl(b"terminated".to_vec()))
        );
        assert!(child.wait().unwrap().success());
        // Disabled (default): SIGTERM terminates the process as usual
        let mut child = spawn_child(&l, "default");
        assert_eq!(
            world.recv(Duration::from_secs(30)).unwrap().map(|r| r.msg),
            Some(Incoming::Ctrl(b"up".to_vec()))
        );
        send_signal(&child, "-TERM");
        assert_eq!(child.wait().unwrap().signal(), Some(15));
        assert_eq!(cleanup_dead_nodes(&l).unwrap().cleaned, 1);
        drop(world);
        assert_only_global_mgmt_left(&l);
    }

    #[test]
    fn killed_peer_is_detected_and_cleaned() {
        let l = layout("ipc-kill", 1, 4096);
        let _cleanup_l = Cleanup(l.clone());
        let mut world = open(&l, Peer::World);
        let mut child = spawn_child(&l, "default");
        let hello = world.recv(Duration::from_secs(30)).unwrap().map(|r| r.msg);
        assert_eq!(hello, Some(Incoming::Ctrl(b"up".to_vec())));
        assert!(world.peer_alive(Peer::Agent(0)).unwrap());
        world.send_hot(Peer::Agent(0), &frame(1)).unwrap();
        child.kill().unwrap();
        child.wait().unwrap();
        assert!(!world.peer_alive(Peer::Agent(0)).unwrap());
        let dead = dead_nodes(&l).unwrap();
        assert_eq!(dead.len(), 1, "{dead:?}");
        assert_eq!(dead[0].name, "agent-0");
        let report = cleanup_dead_nodes(&l).unwrap();
        assert_eq!(
            report,
            CleanupReport {
                cleaned: 1,
                failed: 0
            }
        );
        assert!(dead_nodes(&l).unwrap().is_empty());
        // the dead agent's subscriber is gone: the world sees it
        assert!(matches!(
            world.send_hot(Peer::Agent(0), &frame(2)),
            Err(TransportError::PeerGone { .. })
        ));
        drop(world);
        assert_only_global_mgmt_left(&l);
    }
}
