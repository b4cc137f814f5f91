//! Opening the run's iceoryx2 nodes and services, race-free: every process opens every
//! service with `open_or_create` and the same explicit settings (the limits of
//! [`crate::limits`]), and retries transient failures (another process creating or
//! removing the same service right now) until [`IpcOptions::open_timeout`].

use std::time::{Duration, Instant};

use iceoryx2::config::Config;
use iceoryx2::prelude::*;
use iceoryx2::service::builder::event::EventOpenOrCreateError;
use iceoryx2::service::builder::event::{EventCreateError, EventOpenError};
use iceoryx2::service::builder::publish_subscribe::{
    PublishSubscribeCreateError, PublishSubscribeOpenError, PublishSubscribeOpenOrCreateError,
};
use iceoryx2::service::port_factory::event::PortFactory as EventFactory;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;
use shared::transport::{Peer, SwarmLayout, TransportError, STATE_BUFFER_SIZE};

use crate::config::IpcOptions;
use crate::header::MsgHeader;
use crate::limits::{
    inbox_service_names, mail_service_name, shard_of, state_nodes, InboxLimits, BORROWED_SAMPLES,
    EVENT_ID_MAX, SPARE_SENDERS, STATE_MAX_WATCHERS, STATE_SERVICE, STATE_WAKE_SERVICE,
};

pub(crate) fn service_name(name: &str) -> Result<ServiceName, TransportError> {
    ServiceName::new(name).map_err(|e| TransportError::Open {
        what: format!("iceoryx2 service `{name}` (invalid name)"),
        source: Box::new(e),
    })
}

pub(crate) fn open_deadline(options: &IpcOptions) -> Instant {
    let now = Instant::now();
    now.checked_add(options.open_timeout)
        .unwrap_or(now + Duration::from_secs(3600))
}

/// Retries `f` on transient failures until `deadline`.
pub(crate) fn retry<T, E: std::error::Error + Send + Sync + 'static>(
    service: &str,
    deadline: Instant,
    transient: impl Fn(&E) -> bool,
    mut f: impl FnMut() -> Result<T, E>,
) -> Result<T, TransportError> {
    let mut backoff = Duration::from_micros(200);
    loop {
        match f() {
            Ok(v) => return Ok(v),
            Err(e) if transient(&e) && Instant::now() < deadline => {
                tracing::debug!(service, error = ?e, "transient service open failure, retrying");
                std::thread::sleep(backoff);
                backoff = (backoff * 2).min(Duration::from_millis(50));
            }
            Err(e) => {
                return Err(TransportError::Open {
                    what: format!("iceoryx2 service `{service}`"),
                    source: Box::new(e),
                })
            }
        }
    }
}

pub(crate) fn pubsub_transient(e: &PublishSubscribeOpenOrCreateError) -> bool {
    use PublishSubscribeCreateError as C;
    use PublishSubscribeOpenError as O;
    match e {
        PublishSubscribeOpenOrCreateError::SystemInFlux => true,
        PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(o) => matches!(
            o,
            O::Interrupt
                | O::DoesNotExist
                | O::ServiceInCorruptedState
                | O::HangsInCreation
                | O::IsMarkedForDestruction
                | O::InternalFailure
        ),
        PublishSubscribeOpenOrCreateError::PublishSubscribeCreateError(c) => matches!(
            c,
            C::Interrupt
                | C::ServiceInCorruptedState
                | C::AlreadyExists
                | C::IsBeingCreatedByAnotherInstance
                | C::HangsInCreation
                | C::InternalFailure
        ),
    }
}

pub(crate) fn event_transient(e: &EventOpenOrCreateError) -> bool {
    use EventCreateError as C;
    use EventOpenError as O;
    match e {
        EventOpenOrCreateError::SystemInFlux => true,
        EventOpenOrCreateError::EventOpenError(o) => matches!(
            o,
            O::Interrupt
                | O::DoesNotExist
                | O::ServiceInCorruptedState
                | O::HangsInCreation
                | O::IsMarkedForDestruction
                | O::InternalFailure
        ),
        EventOpenOrCreateError::EventCreateError(c) => matches!(
            c,
            C::Interrupt
                | C::ServiceInCorruptedState
                | C::AlreadyExists
                | C::IsBeingCreatedByAnotherInstance
                | C::InternalFailure
        ),
    }
}

/// How a publisher whose first samples hold `initial` bytes grows them up to `max`:
/// by powers of two, or not at all when they already hold `max`.
pub(crate) fn slice_allocation(max: usize, initial: usize) -> AllocationStrategy {
    if max > initial {
        AllocationStrategy::PowerOfTwo
    } else {
        AllocationStrategy::Static
    }
}

pub(crate) type MailService<S> = PubSubFactory<S, [u8], MsgHeader>;
pub(crate) type StateService<S> = PubSubFactory<S, [u8], ()>;

/// Services of one peer's inbox: the pub-sub services of its shards (`shards`, in
/// `mail`'s order: every shard for the owner, the sender's own for a sender) and its
/// wake service.
pub(crate) struct InboxServices<S: Service> {
    pub(crate) mail: Vec<MailService<S>>,
    pub(crate) shards: Vec<usize>,
    pub(crate) wake: EventFactory<S>,
}

/// Opens `owner`'s inbox services: the shard `sender` sends to (a sender's), or every
/// shard (`None`: the owner's).
pub(crate) fn open_inbox_services<S: Service>(
    node: &Node<S>,
    layout: &SwarmLayout,
    owner: Peer,
    sender: Option<Peer>,
    deadline: Instant,
) -> Result<InboxServices<S>, TransportError> {
    let lim = InboxLimits::of(layout, owner);
    let (_, wake_n) = inbox_service_names(owner);
    let shards: Vec<usize> = match sender {
        Some(p) => vec![shard_of(lim.shards, p)],
        None => (0..lim.shards).collect(),
    };
    let mut mail = Vec::with_capacity(shards.len());
    for &k in &shards {
        let mail_n = mail_service_name(owner, k);
        let name = service_name(&mail_n)?;
        mail.push(retry(&mail_n, deadline, pubsub_transient, || {
            node.service_builder(&name)
                .publish_subscribe::<[u8]>()
                .user_header::<MsgHeader>()
                .enable_safe_overflow(false)
                .history_size(0)
                .subscriber_max_buffer_size(lim.buffer)
                .subscriber_max_borrowed_samples(BORROWED_SAMPLES)
                .max_publishers(lim.max_publishers)
                .max_subscribers(lim.max_subscribers)
                .max_nodes(lim.max_nodes)
                .open_or_create()
        })?);
    }

    let name = service_name(&wake_n)?;
    let wake = retry(&wake_n, deadline, event_transient, || {
        node.service_builder(&name)
            .event()
            .max_notifiers(lim.max_notifiers)
            .max_listeners(lim.max_listeners)
            .max_nodes(lim.max_wake_nodes)
            .event_id_max_value(lim.event_id_max)
            .disable_notifier_created_event()
            .disable_notifier_dropped_event()
            .disable_notifier_dead_event()
            .disable_deadline()
            .open_or_create()
    })?;
    Ok(InboxServices { mail, shards, wake })
}

pub(crate) fn open_state_services<S: Service>(
    node: &Node<S>,
    deadline: Instant,
) -> Result<(StateService<S>, EventFactory<S>), TransportError> {
    let name = service_name(STATE_SERVICE)?;
    let state = retry(STATE_SERVICE, deadline, pubsub_transient, || {
        node.service_builder(&name)
            .publish_subscribe::<[u8]>()
            .enable_safe_overflow(true)
            .history_size(1)
            .subscriber_max_buffer_size(STATE_BUFFER_SIZE)
            .subscriber_max_borrowed_samples(BORROWED_SAMPLES)
            .max_publishers(1 + SPARE_SENDERS)
            .max_subscribers(STATE_MAX_WATCHERS)
            .max_nodes(state_nodes())
            .open_or_create()
    })?;
    let name = service_name(STATE_WAKE_SERVICE)?;
    let wake = retry(STATE_WAKE_SERVICE, deadline, event_transient, || {
        node.service_builder(&name)
            .event()
            .max_notifiers(1 + SPARE_SENDERS)
            .max_listeners(STATE_MAX_WATCHERS)
            .max_nodes(state_nodes())
            .event_id_max_value(EVENT_ID_MAX)
            .disable_notifier_created_event()
            .disable_notifier_dropped_event()
            .disable_notifier_dead_event()
            .disable_deadline()
            .open_or_create()
    })?;
    Ok((state, wake))
}

pub(crate) fn create_node<S: Service>(
    name: &str,
    config: &Config,
    options: &IpcOptions,
) -> Result<Node<S>, TransportError> {
    let node_name = NodeName::new(name).map_err(|e| TransportError::Open {
        what: format!("iceoryx2 node `{name}` (invalid name)"),
        source: Box::new(e),
    })?;
    NodeBuilder::new()
        .name(&node_name)
        .config(config)
        .signal_handling_mode(options.signal_handling)
        .create::<S>()
        .map_err(|e| TransportError::Open {
            what: format!("iceoryx2 node `{name}`"),
            source: Box::new(e),
        })
}

pub(crate) fn port_err(
    service: &str,
    port: &'static str,
    e: impl std::error::Error + Send + Sync + 'static,
) -> TransportError {
    TransportError::Open {
        what: format!("a {port} port on iceoryx2 service `{service}`"),
        source: Box::new(e),
    }
}

pub(crate) fn wait_err(e: impl std::error::Error + Send + Sync + 'static) -> TransportError {
    TransportError::Wait {
        source: Box::new(e),
    }
}
