//! The world's lattice-state broadcast: its publisher (`StateOutbox`, held by the
//! world's endpoint) and any number of observers ([`StateWatcher`], up to
//! [`STATE_MAX_WATCHERS`](crate::STATE_MAX_WATCHERS)).
//!
//! The opposite of the inboxes' buffer-full policy: safe overflow is enabled, a slow
//! observer loses the oldest states, the world never waits; a new observer first gets
//! the newest state published (history 1).

use std::time::Duration;

use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::event::PortFactory as EventFactory;
use shared::transport::{
    deadline_after, remaining, Peer, StateObserver, SwarmLayout, TransportError,
};

use crate::config::{run_config, IpcOptions};
use crate::limits::{
    EVENT_MAIL, INITIAL_CTRL_SLICE, LOANED_SAMPLES, STATE_SERVICE, STATE_WAKE_SERVICE,
};
use crate::open::{
    create_node, open_deadline, open_state_services, port_err, slice_allocation, wait_err,
    StateService,
};
use crate::service;

/// The world's publisher of the state broadcast.
pub(crate) struct StateOutbox<S: Service> {
    publisher: Publisher<S, [u8], ()>,
    notifier: Notifier<S>,
    service: StateService<S>,
    _wake: EventFactory<S>,
}

impl<S: Service> StateOutbox<S> {
    /// Opens the state services and the publisher of the world's endpoint (of `node`).
    pub(crate) fn open(
        node: &Node<S>,
        layout: &SwarmLayout,
        deadline: std::time::Instant,
    ) -> Result<Self, TransportError> {
        let (service, wake) = open_state_services(node, deadline)?;
        let initial = layout.max_ctrl_bytes.min(INITIAL_CTRL_SLICE);
        let publisher = service
            .publisher_builder()
            .max_loaned_samples(LOANED_SAMPLES)
            .initial_max_slice_len(initial)
            .allocation_strategy(slice_allocation(layout.max_ctrl_bytes, initial))
            .backpressure_strategy(BackpressureStrategy::DiscardData)
            .create()
            .map_err(|e| port_err(STATE_SERVICE, "publisher", e))?;
        let notifier = wake
            .notifier_builder()
            .default_event_id(EventId::new(EVENT_MAIL))
            .create()
            .map_err(|e| port_err(STATE_WAKE_SERVICE, "notifier", e))?;
        Ok(StateOutbox {
            publisher,
            notifier,
            service,
            _wake: wake,
        })
    }

    /// Whether anyone watches (a subscriber of the state service exists).
    pub(crate) fn has_watchers(&self) -> bool {
        self.service.dynamic_config().number_of_subscribers() > 0
    }

    /// Hands the newest state to watchers that connected since the last publish
    /// (history), without waiting for the next publish.
    pub(crate) fn connect_watchers(&self) {
        if let Err(e) = self.publisher.update_connections() {
            tracing::debug!(error = ?e, "state publisher could not connect to every watcher");
        }
    }

    /// Publishes one snapshot (at most the layout's `max_ctrl_bytes`: the caller checks)
    /// and wakes the watchers if anyone received it; `me` names the world in errors.
    pub(crate) fn publish(&mut self, me: Peer, bytes: &[u8]) -> Result<(), TransportError> {
        let sample =
            self.publisher
                .loan_slice_uninit(bytes.len())
                .map_err(|e| TransportError::Send {
                    to: me,
                    what: "loan of a state sample",
                    source: Box::new(e),
                })?;
        let sample = sample.write_from_slice(bytes);
        let n = sample.send().map_err(|e| TransportError::Send {
            to: me,
            what: "state broadcast",
            source: Box::new(e),
        })?;
        if n > 0 {
            self.notifier.notify().map_err(|e| TransportError::Send {
                to: me,
                what: "state broadcast's notification",
                source: Box::new(e),
            })?;
        }
        Ok(())
    }
}

/// An observer of the world's lattice-state broadcast (any process, any
/// number up to [`STATE_MAX_WATCHERS`](crate::STATE_MAX_WATCHERS)). Receives the newest state published
/// before it opened, then every state it keeps up with; a slow watcher loses
/// the oldest buffered states. `!Send` like [`IpcTransport`](crate::IpcTransport).
pub struct StateWatcher<S: Service = service::Ipc> {
    listener: Listener<S>,
    subscriber: Subscriber<S, [u8], ()>,
    _services: (StateService<S>, EventFactory<S>),
    node: Node<S>,
}

impl<S: Service> std::fmt::Debug for StateWatcher<S> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("StateWatcher")
            .field("node", &self.node.name().as_str())
            .finish_non_exhaustive()
    }
}

impl<S: Service> StateWatcher<S> {
    /// Opens a watcher; its node is called `watcher-<tag>`.
    pub fn open(
        layout: &SwarmLayout,
        tag: &str,
        options: &IpcOptions,
    ) -> Result<Self, TransportError> {
        layout.validate()?;
        let config = run_config(layout, options)?;
        {
            let node = create_node::<S>(&format!("watcher-{tag}"), &config, options)?;
            let deadline = open_deadline(options);
            let (service, wake) = open_state_services(&node, deadline)?;
            let listener = wake
                .listener_builder()
                .create()
                .map_err(|e| port_err(STATE_WAKE_SERVICE, "listener", e))?;
            let subscriber = service
                .subscriber_builder()
                .history_request(1)
                .create()
                .map_err(|e| port_err(STATE_SERVICE, "subscriber", e))?;
            Ok(Self {
                listener,
                subscriber,
                _services: (service, wake),
                node,
            })
        }
    }
}

impl<S: Service> StateObserver for StateWatcher<S> {
    fn try_next(&mut self) -> Result<Option<Vec<u8>>, TransportError> {
        match self.subscriber.receive() {
            Ok(Some(s)) => Ok(Some(s.payload().to_vec())),
            Ok(None) => Ok(None),
            Err(e) => Err(TransportError::Receive {
                what: format!("iceoryx2 service `{STATE_SERVICE}`"),
                source: Box::new(e),
            }),
        }
    }

    fn next(&mut self, timeout: Duration) -> Result<Option<Vec<u8>>, TransportError> {
        let deadline = deadline_after(timeout);
        loop {
            match self.listener.try_wait(|_| {}) {
                Ok(_) | Err(ListenerWaitError::InterruptSignal) => {}
                Err(e) => return Err(wait_err(e)),
            }
            if let Some(s) = self.try_next()? {
                return Ok(Some(s));
            }
            let remaining = remaining(deadline);
            if remaining.is_zero() {
                return Ok(None);
            }
            match self.listener.timed_wait(|_| {}, remaining) {
                Ok(_) | Err(ListenerWaitError::InterruptSignal) => {}
                Err(e) => return Err(wait_err(e)),
            }
        }
    }
}
