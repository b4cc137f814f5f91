//! iceoryx2 shared-memory backend (one host, one process per peer).
//!
//! # Services
//!
//! All services of a run live in their own iceoryx2 namespace: the config's
//! `global.prefix` is derived from [`SwarmLayout::run_id`] (see [`run_prefix`]),
//! so two runs (or two parallel tests) never see each other. Every peer `P`
//! (`world`, `coordinator`, `agent-<i>`) owns an inbox made of two services:
//!
//! | service          | pattern                               | purpose                  |
//! |------------------|---------------------------------------|--------------------------|
//! | `swarm/P/inbox`  | pub-sub, `[u8]`, header `MsgHeader`   | hot frames ([`FLAG_HOT`], 32 bytes) and control messages (≤ max_ctrl_bytes) |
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
//! # Senders
//!
//! Every message carries a [`MsgHeader`] written by the sending endpoint: its
//! own peer code, flags and a per-pair sequence number. The receiving endpoint
//! keeps the sender with each queued message and returns it with the message
//! ([`Received::from`]), so the application can refuse a message in
//! another peer's name. The header is written by the sending process into
//! shared memory it can write: this guards against a process that uses this
//! crate, not against one that writes the run's shared memory directly.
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
//! with an adaptive yield/sleep wait) for up to [`IpcOptions::send_timeout`]; if
//! there is still no room the message is not delivered and the send fails with
//! [`TransportError::ReceiverFull`]. The state broadcast is the opposite: safe
//! overflow enabled, observers lose the oldest states, the world never waits.
//!
//! # Start-up and shut-down
//!
//! A send to a peer whose inbox does not exist yet fails with
//! [`TransportError::NotConnected`] (use [`Transport::wait_connected`]). A
//! subtle iceoryx2 property: a receiver connects to a new publisher only when
//! it next receives; if the publisher is dropped before that, everything it
//! sent is lost silently. Therefore, after the first delivery to a peer, the
//! endpoint sends it a tiny internal probe; the peer's next drain connects to
//! all of the sender's ports and answers. Dropping an endpoint (or
//! [`IpcTransport::close`]) waits up to [`IpcOptions::linger`] for the
//! answers of live peers that have not confirmed yet (normally none: they
//! confirmed long before). Probes and answers never reach the application.
//!
//! # Ordering
//!
//! Messages from one sender are delivered in the order they were sent, across
//! both kinds (one queue per sender→receiver connection; each message also
//! carries a per-pair sequence number in its user header, which the receiver
//! checks). There is no order between different senders.
//!
//! # Threads
//!
//! `IpcTransport<service::Ipc>` (the default: iceoryx2's `ipc` service with
//! futex events, see [`crate::service`]) is `!Send`: its ports use a
//! single-threaded reference count. Keep it on the thread that
//! opened it. [`IpcTransportThreadsafe`] (`service::IpcThreadsafe`, mutex
//! protected ports) is `Send` and talks to the same services, e.g. for a tokio
//! based process that needs to move the endpoint into `spawn_blocking`.
//!
//! # Files
//!
//! iceoryx2 0.10 keeps its files in two places, every name beginning with the
//! run prefix: `/dev/shm/<prefix>*` (POSIX shared memory: data segments,
//! dynamic service configs, connections, node monitors) and its root
//! directory, by default `/tmp/iceoryx2/`, here [`IPC_ROOT`] =
//! `/dev/shm/iceoryx2/` (static service configs `services/<prefix>*.service`,
//! node details and tags `nodes/<node id>/<prefix>*`). The events' futex
//! words live in POSIX shared memory too (`service`; iceoryx2's own unix
//! datagram sockets, `<prefix>*.event` in the root directory, are not used).
//! When every endpoint of a run is dropped iceoryx2 removes all of them
//! except one persistent segment per prefix, the node-id counter
//! `/dev/shm/<prefix><hash>_node.<version>.global_mgmt`; [`remove_run_resources`] deletes that and whatever a crashed run left.

use std::collections::{HashMap, VecDeque};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use iceoryx2::config::Config;
use iceoryx2::node::{NodeView, NodeWaitFailure};
use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::port::{BackpressureAction, BackpressureInfo, SendError};
use iceoryx2::prelude::*;
use iceoryx2::service::builder::event::EventOpenOrCreateError;
use iceoryx2::service::builder::event::{EventCreateError, EventOpenError};
use iceoryx2::service::builder::publish_subscribe::{
    PublishSubscribeCreateError, PublishSubscribeOpenError, PublishSubscribeOpenOrCreateError,
};
use iceoryx2::service::port_factory::event::PortFactory as EventFactory;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;

use crate::service;
use shared::transport::{
    ctrl_buffer_size, deadline_after, hot_buffer_size, remaining, remaining_at, HotFrame, Incoming,
    Peer, Received, StateBroadcast, StateObserver, SwarmLayout, Transport, TransportError,
    STATE_BUFFER_SIZE,
};

/// The thread-safe variant of the iceoryx2 backend (`Send`).
pub type IpcTransportThreadsafe = IpcTransport<service::IpcThreadsafe>;

/// Event id of a notification that names no subscriber (a sender's retry while the
/// receiver has not connected yet): the receiver drains its subscriber fully.
const EVENT_MAIL: usize = 1;
/// Event id a sender notifies after a message (hot or control): the receiver takes one
/// more message from its subscriber.
pub const EVENT_MSG: usize = 2;
/// Greatest event id used (services are created with this maximum). Keep it
/// small: every listener wake-up scans all ids; iceoryx2's default of 255
/// cost ~5 us per ping-pong round trip.
const EVENT_ID_MAX: usize = 7;
/// Spare publisher/notifier slots per inbox (restarted senders whose dead
/// predecessor was not cleaned up yet).
const SPARE_SENDERS: usize = 2;
/// Subscribers/listeners per inbox: the owner plus one spare.
const INBOX_RECEIVERS: usize = 2;
/// Extra node slots per inbox service (owner, spares, tools).
const SPARE_NODES: usize = 4;
/// Borrowed samples per subscriber; we copy out and release at once.
const BORROWED_SAMPLES: usize = 2;
/// Loans per publisher; we loan one sample at a time.
const LOANED_SAMPLES: usize = 2;
/// First size of a control sample; grows by powers of two up to max_ctrl_bytes.
const INITIAL_CTRL_SLICE: usize = 4096;

/// With `HandleTerminationRequests`, the longest a blocked `recv` goes
/// without checking for a caught SIGINT/SIGTERM.
const TERMINATION_POLL: Duration = Duration::from_millis(100);
/// With `HandleTerminationRequests`, how often a `recv` that keeps finding messages looks
/// at the termination flag (each look takes iceoryx2's signal-handler mutex twice): at
/// most this long after a signal, well within [`TERMINATION_POLL`].
const TERMINATION_CHECK_EVERY: Duration = Duration::from_millis(10);

/// Maximum number of simultaneous state watchers per run.
pub const STATE_MAX_WATCHERS: usize = 16;

/// Options of the iceoryx2 backend. Must not influence service settings, so
/// processes may differ in them.
#[derive(Clone, Debug)]
pub struct IpcOptions {
    /// Signal handling of the endpoint's iceoryx2 node. Default `Disabled`:
    /// iceoryx2 installs no handler and SIGINT/SIGTERM keep their default or
    /// application (e.g. tokio) disposition; the coordinator handles signals
    /// itself. `HandleTerminationRequests`: iceoryx2's capture handlers for
    /// SIGINT/SIGTERM (and other non-fatal signals) are installed when the
    /// endpoint opens, the process is no longer terminated by them, and a
    /// blocked [`Transport::recv`] returns
    /// [`TransportError::TerminationRequested`] instead (within 100 ms: in
    /// that mode recv waits in slices of at most 100 ms, since the signal may
    /// be delivered to another thread).
    pub signal_handling: SignalHandlingMode,
    /// Let iceoryx2 scan for and remove dead nodes whenever a node is created
    /// or destroyed and whenever a service is opened. Default `false`: many
    /// processes doing that at once raced in iceoryx2 (upstream issues 1578,
    /// 1880); the coordinator calls [`cleanup_dead_nodes`] once instead.
    pub auto_cleanup_dead_nodes: bool,
    /// How long a send waits for room in a full inbox before failing with
    /// [`TransportError::ReceiverFull`].
    pub send_timeout: Duration,
    /// How long opening retries transient iceoryx2 failures (another process
    /// is creating or removing the same service right now).
    pub open_timeout: Duration,
    /// How long dropping an endpoint waits, at most, for peers that have not
    /// yet confirmed their connection (see [`IpcTransport::close`]). Without
    /// it, messages sent shortly before exiting to a peer that has not
    /// received since we opened are lost. 0 disables the wait.
    pub linger: Duration,
}

impl Default for IpcOptions {
    fn default() -> Self {
        Self {
            signal_handling: SignalHandlingMode::Disabled,
            auto_cleanup_dead_nodes: false,
            send_timeout: Duration::from_secs(1),
            open_timeout: Duration::from_secs(5),
            linger: Duration::from_secs(1),
        }
    }
}

/// Prefix of every iceoryx2 resource of the run `run_id`: `rl-<id>_`, where
/// `<id>` keeps `[A-Za-z0-9-]` and maps everything else to `-`; if that
/// changed something or `<id>` is longer than 24 characters it is cut to 16
/// and a 48-bit hash of the original is appended (at most 33 characters in
/// all: unix socket paths of iceoryx2 events must stay below 108 bytes).
/// Since `<id>` never contains `_`, no run's prefix is a prefix of another's.
pub fn run_prefix(run_id: &str) -> String {
    let mut id: String = run_id
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' {
                c
            } else {
                '-'
            }
        })
        .collect();
    if id != run_id || id.len() > 24 {
        id.truncate(16);
        id.push_str(&format!(
            "-{:012x}",
            fnv1a(run_id.as_bytes()) & 0xffff_ffff_ffff
        ));
    }
    format!("rl-{id}_")
}

fn fnv1a(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in bytes {
        h ^= u64::from(*b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// Where iceoryx2 keeps its non-shared-memory files (static service configs,
/// node monitors/details/tags, event sockets). iceoryx2's default is
/// `/tmp/iceoryx2/`, which on this host is a disk: every static file is
/// fsync'ed, and opening the endpoints of a 32-agent swarm took 3.8 s there
/// against 0.23 s on tmpfs. Identical for every process of the project.
#[cfg(target_os = "linux")]
pub const IPC_ROOT: &str = "/dev/shm/iceoryx2/";

/// The iceoryx2 config of a run: iceoryx2 defaults (deliberately *not* the
/// global config, which depends on config files and the working directory),
/// the root [`IPC_ROOT`], the run's prefix, and the dead-node cleanup switches.
pub fn run_config(layout: &SwarmLayout, options: &IpcOptions) -> Result<Config, TransportError> {
    prefix_config(&run_prefix(&layout.run_id), options)
}

/// [`run_config`] for the run whose files begin with `prefix` (see [`run_prefix`]): for a
/// sweep that finds runs by their files and does not know their ids.
pub fn prefix_config(prefix: &str, options: &IpcOptions) -> Result<Config, TransportError> {
    let mut config = Config::default();
    config.global.prefix = FileName::new(prefix.as_bytes())
        .map_err(|e| TransportError::InvalidLayout(format!("run prefix {prefix:?}: {e:?}")))?;
    #[cfg(target_os = "linux")]
    {
        let root = iceoryx2::prelude::Path::new(IPC_ROOT.as_bytes()).map_err(|e| {
            TransportError::InvalidLayout(format!("iceoryx2 root {IPC_ROOT:?}: {e:?}"))
        })?;
        config.global.set_root_path(&root);
    }
    let auto = options.auto_cleanup_dead_nodes;
    config.global.node.cleanup_dead_nodes_on_creation = auto;
    config.global.node.cleanup_dead_nodes_on_destruction = auto;
    config.global.service.cleanup_dead_nodes_on_open = auto;
    Ok(config)
}

/// A hot frame as a typed iceoryx2 sample: [`HotFrame`] (`#[repr(C)]`, six integers)
/// under the iceoryx2 type name it has always had, so that `shared` needs no iceoryx2.
/// The inbox carries hot frames as [`encode_hot`]'s bytes (one service for both kinds);
/// this type is for raw iceoryx2 services of one frame type (the ping-pong example).
#[repr(transparent)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct HotSample(pub HotFrame);

// SAFETY: `HotFrame` is `#[repr(C)]` and holds only `u32`s and `u64`s (no pointers, no
// references, no heap), so it is valid in any process that maps it; the wrapper is
// `#[repr(transparent)]`. The type name is the one the derive gave `HotFrame`.
unsafe impl ZeroCopySend for HotSample {
    unsafe fn type_name() -> &'static str {
        "rlswarm::HotFrame.v1"
    }
}

/// Per-sender→receiver ordering information carried by every inbox message.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("rlswarm::MsgHeader.v1")]
pub struct MsgHeader {
    /// [`peer_code`] of the sender.
    pub sender: u32,
    /// Transport-internal message kinds ([`FLAG_PROBE`], [`FLAG_PROBE_ACK`]);
    /// 0 for application messages.
    pub flags: u32,
    /// Sequence number of the message on the sender→receiver pair, shared by
    /// hot and control messages; incremented only on successful delivery.
    pub seq: u64,
}

/// Internal control message "tell me when you are connected to my ports".
pub const FLAG_PROBE: u32 = 1;
/// Internal answer to [`FLAG_PROBE`]: the receiver has connected its
/// subscribers to every port of the prober and drained everything before it.
pub const FLAG_PROBE_ACK: u32 = 2;
/// An application's hot frame (the payload is [`encode_hot`]'s 32 bytes); a message
/// with flags 0 is an application's control message.
pub const FLAG_HOT: u32 = 4;
/// Length of an encoded [`HotFrame`].
pub const HOT_BYTES: usize = 32;

/// A hot frame as the inbox carries it: its six fields, little-endian, in order.
pub fn encode_hot(f: &HotFrame) -> [u8; HOT_BYTES] {
    let mut b = [0u8; HOT_BYTES];
    b[0..4].copy_from_slice(&f.kind.to_le_bytes());
    b[4..8].copy_from_slice(&f.module.to_le_bytes());
    b[8..12].copy_from_slice(&f.episode.to_le_bytes());
    b[12..16].copy_from_slice(&f.step.to_le_bytes());
    b[16..24].copy_from_slice(&f.a.to_le_bytes());
    b[24..32].copy_from_slice(&f.b.to_le_bytes());
    b
}

/// The frame [`encode_hot`] wrote, or `None` if `b` is not 32 bytes long.
pub fn decode_hot(b: &[u8]) -> Option<HotFrame> {
    let b: &[u8; HOT_BYTES] = b.try_into().ok()?;
    let u32_at = |i: usize| u32::from_le_bytes([b[i], b[i + 1], b[i + 2], b[i + 3]]);
    let u64_at = |i: usize| {
        let mut w = [0u8; 8];
        w.copy_from_slice(&b[i..i + 8]);
        u64::from_le_bytes(w)
    };
    Some(HotFrame {
        kind: u32_at(0),
        module: u32_at(4),
        episode: u32_at(8),
        step: u32_at(12),
        a: u64_at(16),
        b: u64_at(24),
    })
}

fn peer_code(p: Peer) -> u32 {
    match p {
        Peer::World => u32::MAX,
        Peer::Coordinator => u32::MAX - 1,
        Peer::Agent(i) => i,
    }
}

fn code_peer(code: u32) -> Peer {
    match code {
        u32::MAX => Peer::World,
        c if c == u32::MAX - 1 => Peer::Coordinator,
        i => Peer::Agent(i),
    }
}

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

fn state_nodes() -> usize {
    STATE_MAX_WATCHERS + 4
}

// ---------------------------------------------------------------------------
// opening services (race-free: open_or_create, identical settings, retries)
// ---------------------------------------------------------------------------

fn service_name(name: &str) -> Result<ServiceName, TransportError> {
    ServiceName::new(name).map_err(|e| TransportError::Open {
        what: format!("iceoryx2 service `{name}` (invalid name)"),
        source: Box::new(e),
    })
}

fn open_deadline(options: &IpcOptions) -> Instant {
    let now = Instant::now();
    now.checked_add(options.open_timeout)
        .unwrap_or(now + Duration::from_secs(3600))
}

/// Retries `f` on transient failures until `deadline`.
fn retry<T, E: std::error::Error + Send + Sync + 'static>(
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

fn pubsub_transient(e: &PublishSubscribeOpenOrCreateError) -> bool {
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

fn event_transient(e: &EventOpenOrCreateError) -> bool {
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

type MailService<S> = PubSubFactory<S, [u8], MsgHeader>;
type StateService<S> = PubSubFactory<S, [u8], ()>;

struct InboxServices<S: Service> {
    mail: MailService<S>,
    wake: EventFactory<S>,
}

fn open_inbox_services<S: Service>(
    node: &Node<S>,
    layout: &SwarmLayout,
    owner: Peer,
    deadline: Instant,
) -> Result<InboxServices<S>, TransportError> {
    let lim = InboxLimits::of(layout, owner);
    let (mail_n, wake_n) = inbox_service_names(owner);

    let name = service_name(&mail_n)?;
    let mail = retry(&mail_n, deadline, pubsub_transient, || {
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
    })?;

    let name = service_name(&wake_n)?;
    let wake = retry(&wake_n, deadline, event_transient, || {
        node.service_builder(&name)
            .event()
            .max_notifiers(lim.max_notifiers)
            .max_listeners(lim.max_listeners)
            .max_nodes(lim.max_nodes)
            .event_id_max_value(EVENT_ID_MAX)
            .disable_notifier_created_event()
            .disable_notifier_dropped_event()
            .disable_notifier_dead_event()
            .disable_deadline()
            .open_or_create()
    })?;
    Ok(InboxServices { mail, wake })
}

fn open_state_services<S: Service>(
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

fn create_node<S: Service>(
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

fn port_err(
    service: &str,
    port: &'static str,
    e: impl std::error::Error + Send + Sync + 'static,
) -> TransportError {
    TransportError::Open {
        what: format!("a {port} port on iceoryx2 service `{service}`"),
        source: Box::new(e),
    }
}

fn backpressure_handler(bound: Duration) -> impl Fn(&BackpressureInfo) -> BackpressureAction {
    move |info: &BackpressureInfo| {
        if info.elapsed_time < bound {
            BackpressureAction::Retry
        } else {
            BackpressureAction::DiscardDataAndFail
        }
    }
}

fn wait_err(e: impl std::error::Error + Send + Sync + 'static) -> TransportError {
    TransportError::Wait {
        source: Box::new(e),
    }
}

// ---------------------------------------------------------------------------
// the endpoint
// ---------------------------------------------------------------------------

struct Outbox<S: Service> {
    /// The peer this outbox sends to.
    to: Peer,
    mail: Publisher<S, [u8], MsgHeader>,
    notifier: Notifier<S>,
    services: InboxServices<S>,
    next_seq: u64,
    delivered: bool,
    /// An application message was delivered (internal answers do not count).
    app_delivered: bool,
    /// A probe was sent after the first delivery.
    probe_sent: bool,
    /// The receiver acknowledged a probe: it is connected to all our ports,
    /// so what we send stays receivable even after we exit.
    confirmed: bool,
}

struct StateOutbox<S: Service> {
    publisher: Publisher<S, [u8], ()>,
    notifier: Notifier<S>,
    service: StateService<S>,
    _wake: EventFactory<S>,
}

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

/// The index of peer `p` in the per-peer vectors of a layout of `agents` agents: agents
/// first, then the world, then the coordinator; `None` for an agent beyond the layout.
fn peer_slot(agents: u32, p: Peer) -> Option<usize> {
    match p {
        Peer::Agent(i) if i < agents => Some(i as usize),
        Peer::Agent(_) => None,
        Peer::World => Some(agents as usize),
        Peer::Coordinator => Some(agents as usize + 1),
    }
}

/// [`peer_slot`] of the peer a header's sender code names.
fn code_slot(agents: u32, code: u32) -> Option<usize> {
    peer_slot(agents, code_peer(code))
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
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
struct Pending {
    messages: u64,
}

impl Pending {
    const ALL: Pending = Pending { messages: u64::MAX };

    fn any(self) -> bool {
        self.messages > 0
    }

    fn add(&mut self, id: EventId, count: u64) {
        match id.as_value() {
            EVENT_MSG => self.messages = self.messages.saturating_add(count),
            _ => *self = Pending::ALL,
        }
    }
}

/// One participant's endpoint on the iceoryx2 backend. See the module docs.
///
/// `IpcTransport` (default `S = service::Ipc`) is `!Send`.
pub struct IpcTransport<S: Service = service::Ipc> {
    me: Peer,
    layout: SwarmLayout,
    send_timeout: Duration,
    linger: Duration,
    closed: bool,
    /// Delivered messages with the peer their header names as sender.
    queue: VecDeque<Received>,
    reorder: Reorder,
    /// A drain's messages before they are ordered and queued (kept for its capacity).
    batch: Vec<(MsgHeader, Incoming)>,
    /// When a `recv` that finds messages looks at the termination flag next.
    next_termination_check: Instant,
    listener: Listener<S>,
    sub: Subscriber<S, [u8], MsgHeader>,
    /// By [`peer_slot`]: `Some` for every peer this endpoint sends to.
    outboxes: Vec<Option<Outbox<S>>>,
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
            .field("queued", &self.queue.len())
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
    /// that all shared memory is set up and every failure surfaces here).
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

        let inbox = open_inbox_services(&node, layout, me, deadline)?;
        let (mail_n, wake_n) = inbox_service_names(me);
        // Listener first: once a sender sees our subscriber, its
        // notifications must reach us.
        let listener = inbox
            .wake
            .listener_builder()
            .create()
            .map_err(|e| port_err(&wake_n, "listener", e))?;
        let sub = inbox
            .mail
            .subscriber_builder()
            .create()
            .map_err(|e| port_err(&mail_n, "subscriber", e))?;

        let mut outboxes: Vec<Option<Outbox<S>>> =
            (0..layout.agents as usize + 2).map(|_| None).collect();
        for to in layout.destinations(me) {
            let services = open_inbox_services(&node, layout, to, deadline)?;
            let (mail_n, wake_n) = inbox_service_names(to);
            let initial = layout.max_ctrl_bytes.clamp(HOT_BYTES, INITIAL_CTRL_SLICE);
            let mail = services
                .mail
                .publisher_builder()
                .max_loaned_samples(LOANED_SAMPLES)
                .initial_max_slice_len(initial)
                .allocation_strategy(if layout.max_ctrl_bytes > initial {
                    AllocationStrategy::PowerOfTwo
                } else {
                    AllocationStrategy::Static
                })
                .backpressure_strategy(BackpressureStrategy::RetryUntilDelivered)
                .set_backpressure_handler(backpressure_handler(options.send_timeout))
                .create()
                .map_err(|e| port_err(&mail_n, "publisher", e))?;
            let notifier = services
                .wake
                .notifier_builder()
                .default_event_id(EventId::new(EVENT_MAIL))
                .create()
                .map_err(|e| port_err(&wake_n, "notifier", e))?;
            let slot =
                peer_slot(layout.agents, to).ok_or(TransportError::UnknownPeer { peer: to })?;
            outboxes[slot] = Some(Outbox {
                to,
                mail,
                notifier,
                services,
                next_seq: 0,
                delivered: false,
                app_delivered: false,
                probe_sent: false,
                confirmed: false,
            });
        }

        let state = if me == Peer::World {
            let (service, wake) = open_state_services(&node, deadline)?;
            let initial = layout.max_ctrl_bytes.min(INITIAL_CTRL_SLICE);
            let publisher = service
                .publisher_builder()
                .max_loaned_samples(LOANED_SAMPLES)
                .initial_max_slice_len(initial)
                .allocation_strategy(if layout.max_ctrl_bytes > initial {
                    AllocationStrategy::PowerOfTwo
                } else {
                    AllocationStrategy::Static
                })
                .backpressure_strategy(BackpressureStrategy::DiscardData)
                .create()
                .map_err(|e| port_err(STATE_SERVICE, "publisher", e))?;
            let notifier = wake
                .notifier_builder()
                .default_event_id(EventId::new(EVENT_MAIL))
                .create()
                .map_err(|e| port_err(STATE_WAKE_SERVICE, "notifier", e))?;
            Some(StateOutbox {
                publisher,
                notifier,
                service,
                _wake: wake,
            })
        } else {
            None
        };

        tracing::debug!(peer = %me, run = %layout.run_id, "ipc transport open");
        Ok(Self {
            me,
            layout: layout.clone(),
            send_timeout: options.send_timeout,
            linger: options.linger,
            closed: false,
            queue: VecDeque::new(),
            reorder: Reorder::new(layout.agents),
            batch: Vec::new(),
            next_termination_check: Instant::now(),
            listener,
            sub,
            outboxes,
            state,
            _inbox: inbox,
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
    /// layout's destinations of `me`, every one of them a route `check_route` allows.)
    fn outbox(&mut self, to: Peer) -> Result<&mut Outbox<S>, TransportError> {
        if self.outbox_ref(to).is_none() {
            self.layout.check_route(self.me, to)?;
            return Err(TransportError::UnknownPeer { peer: to });
        }
        Ok(self.outbox_mut(to).expect("looked up above"))
    }

    fn map_send_err(to: Peer, waited: Duration, e: SendError) -> TransportError {
        match e {
            SendError::UnableToDeliver => TransportError::ReceiverFull { to, waited },
            e => TransportError::Send {
                to,
                what: "send",
                source: Box::new(e),
            },
        }
    }

    /// Sends one message to `to` with `attempt` (loan, write, send; returns
    /// the number of recipients) and does the bookkeeping.
    ///
    /// A send reaching nobody although the peer's subscribers exist means the
    /// peer opened its inbox but has not received yet (its subscriber did not
    /// connect to us) and the buffer is already full: iceoryx2 then drops the
    /// sample instead of applying backpressure. We retry (waking the peer) for
    /// up to `send_timeout`, like a full buffer, then report `ReceiverFull`.
    fn send_with(
        &mut self,
        to: Peer,
        flags: u32,
        event: EventId,
        mut attempt: impl FnMut(&mut Outbox<S>, MsgHeader) -> Result<usize, TransportError>,
    ) -> Result<(), TransportError> {
        let sender = peer_code(self.me);
        let timeout = self.send_timeout;
        let ob = self.outbox(to)?;
        let start = Instant::now();
        let mut nap = Duration::from_micros(50);
        loop {
            let header = MsgHeader {
                sender,
                flags,
                seq: ob.next_seq,
            };
            let recipients = attempt(ob, header)?;
            if recipients > 0 {
                ob.delivered = true;
                ob.app_delivered |= flags == 0 || flags == FLAG_HOT;
                ob.next_seq += 1;
                return ob
                    .notifier
                    .notify_with_custom_event_id(event)
                    .map(|_| ())
                    .map_err(|e| TransportError::Send {
                        to,
                        what: "notify",
                        source: Box::new(e),
                    });
            }
            let receiver_exists = ob.services.mail.dynamic_config().number_of_subscribers() > 0;
            if !receiver_exists {
                return Err(if ob.delivered {
                    TransportError::PeerGone { peer: to }
                } else {
                    TransportError::NotConnected { to }
                });
            }
            let waited = start.elapsed();
            if waited >= timeout {
                return Err(TransportError::ReceiverFull { to, waited });
            }
            let _ = ob.notifier.notify();
            std::thread::sleep(nap.min(timeout - waited));
            nap = (nap * 2).min(Duration::from_millis(5));
        }
    }

    fn send_ctrl_flagged(
        &mut self,
        to: Peer,
        flags: u32,
        bytes: &[u8],
    ) -> Result<(), TransportError> {
        let waited = self.send_timeout;
        self.send_with(to, flags, EventId::new(EVENT_MSG), |ob, header| {
            let mut sample =
                ob.mail
                    .loan_slice_uninit(bytes.len())
                    .map_err(|e| TransportError::Send {
                        to,
                        what: "loan of a sample",
                        source: Box::new(e),
                    })?;
            *sample.user_header_mut() = header;
            sample
                .write_from_slice(bytes)
                .send()
                .map_err(|e| Self::map_send_err(to, waited, e))
        })
    }

    /// After the first delivery to `to`, asks it to confirm its connection.
    #[inline]
    fn probe_once(&mut self, to: Peer) {
        match self.outbox_ref(to) {
            Some(ob) if !ob.probe_sent && !ob.confirmed => self.send_probe(to),
            _ => {}
        }
    }

    #[cold]
    fn send_probe(&mut self, to: Peer) {
        match self.send_ctrl_flagged(to, FLAG_PROBE, &[]) {
            Ok(()) => {
                if let Some(ob) = self.outbox_mut(to) {
                    ob.probe_sent = true;
                }
            }
            Err(e) => {
                tracing::debug!(peer = %to, error = %e, "connection probe not sent, will retry")
            }
        }
    }

    /// Handles transport-internal messages found by a drain.
    fn handle_internal(&mut self, probes: Vec<u32>, acks: Vec<u32>) {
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
        let _ = self.sub.update_connections();
        for code in probes {
            let peer = code_peer(code);
            if self.outbox_ref(peer).is_none() {
                continue;
            }
            if let Err(e) = self.send_ctrl_flagged(peer, FLAG_PROBE_ACK, &[]) {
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
                .filter(|ob| {
                    ob.app_delivered && !ob.confirmed && t.peer_connected(ob.to).unwrap_or(false)
                })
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
            match self
                .listener
                .timed_wait(|_| {}, left.min(Duration::from_millis(10)))
            {
                Ok(_) | Err(ListenerWaitError::InterruptSignal) => {}
                Err(e) => return Err(wait_err(e)),
            }
            self.drain(Pending::ALL)?;
        }
    }

    /// Whether `peer`'s endpoint is currently open (its inbox subscribers and
    /// listener exist). Cheap: reads the services' dynamic configs.
    pub fn peer_connected(&self, peer: Peer) -> Result<bool, TransportError> {
        let ob = self.outbox_ref(peer).ok_or(TransportError::NotRoutable {
            from: self.me,
            to: peer,
        })?;
        Ok(
            ob.services.mail.dynamic_config().number_of_subscribers() > 0
                && ob.services.wake.dynamic_config().number_of_listeners() > 0,
        )
    }

    /// Copies everything delivered so far out of the subscribers `pending` names
    /// (releasing the shared-memory samples at once) into the local queue, restoring
    /// per-sender order.
    fn drain(&mut self, pending: Pending) -> Result<(), TransportError> {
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
    ) -> Result<(), TransportError> {
        self.drain_subscribers(batch, pending)?;
        if batch.is_empty() {
            return Ok(());
        }
        // A gap in a sender's sequence means a message it sent earlier is already
        // delivered but was not visible when we drained (one queue per sender keeps
        // them in order, so this is a safeguard): drain fully once more.
        if self.has_gap(batch) {
            self.drain_subscribers(batch, Pending::ALL)?;
        }
        self.order_batch(batch);
        let agents = self.layout.agents;
        let (mut probes, mut acks) = (Vec::new(), Vec::new());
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
                FLAG_PROBE => probes.push(h.sender),
                FLAG_PROBE_ACK => acks.push(h.sender),
                f => tracing::warn!(
                    flags = f,
                    sender = h.sender,
                    "unknown internal message dropped"
                ),
            }
        }
        if !probes.is_empty() || !acks.is_empty() {
            self.handle_internal(probes, acks);
        }
        Ok(())
    }

    fn drain_subscribers(
        &self,
        batch: &mut Vec<(MsgHeader, Incoming)>,
        pending: Pending,
    ) -> Result<(), TransportError> {
        let mut left = pending.messages;
        while left > 0 {
            match self.sub.receive() {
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
                        what: format!("iceoryx2 service `{}`", inbox_service_names(self.me).0),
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
        let agents = self.layout.agents;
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
            if let Err(e) = st.publisher.update_connections() {
                tracing::debug!(error = ?e, "state publisher could not connect to every watcher");
            }
        }
    }

    /// The next queued message.
    fn pop_queued(&mut self) -> Option<Received> {
        self.queue.pop_front()
    }

    /// Consumes pending wake-up events without blocking; says which subscribers they
    /// name.
    fn consume_wakeups(&self) -> Result<Pending, TransportError> {
        let mut pending = Pending::default();
        match self.listener.try_wait(|e| pending.add(e.id, e.count)) {
            Ok(_) => Ok(pending),
            Err(ListenerWaitError::InterruptSignal) => Ok(Pending::ALL),
            Err(e) => Err(wait_err(e)),
        }
    }
}

impl<S: Service> Transport for IpcTransport<S> {
    fn me(&self) -> Peer {
        self.me
    }

    fn send_hot(&mut self, to: Peer, frame: &HotFrame) -> Result<(), TransportError> {
        self.send_ctrl_flagged(to, FLAG_HOT, &encode_hot(frame))?;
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
        self.send_ctrl_flagged(to, 0, bytes)?;
        self.probe_once(to);
        Ok(())
    }

    /// Consumes the pending wake-up events, then drains the subscriber whatever the
    /// events named (a poll is no hot path; it finds what a lost notification left).
    fn try_recv(&mut self) -> Result<Option<Received>, TransportError> {
        if let Some(m) = self.pop_queued() {
            return Ok(Some(m));
        }
        self.connect_state_watchers();
        self.consume_wakeups()?;
        self.drain(Pending::ALL)?;
        Ok(self.pop_queued())
    }

    fn recv(&mut self, timeout: Duration) -> Result<Option<Received>, TransportError> {
        // Messages queued by an earlier drain first.
        if let Some(m) = self.pop_queued() {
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
        let mut pending = self.consume_wakeups()?;
        let handle_signals =
            self.node.signal_handling_mode() == SignalHandlingMode::HandleTerminationRequests;
        let mut force_termination_check = false;
        let mut deadline = None;
        let mut drained_all = false;
        loop {
            if pending.any() {
                drained_all |= pending == Pending::ALL;
                self.drain(pending)?;
                if let Some(m) = self.pop_queued() {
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
            pending = Pending::default();
            match self
                .listener
                .timed_wait(|e| pending.add(e.id, e.count), slice)
            {
                Ok(_) if pending.any() => force_termination_check = false,
                Ok(_) | Err(ListenerWaitError::InterruptSignal) => {
                    pending = Pending::ALL;
                    force_termination_check = true;
                }
                Err(e) => return Err(wait_err(e)),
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
        self.state
            .as_ref()
            .is_some_and(|st| st.service.dynamic_config().number_of_subscribers() > 0)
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
        let sample =
            st.publisher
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
            st.notifier.notify().map_err(|e| TransportError::Send {
                to: me,
                what: "state broadcast's notification",
                source: Box::new(e),
            })?;
        }
        Ok(())
    }
}

// ---------------------------------------------------------------------------
// state watcher
// ---------------------------------------------------------------------------

/// An observer of the world's lattice-state broadcast (any process, any
/// number up to [`STATE_MAX_WATCHERS`]). Receives the newest state published
/// before it opened, then every state it keeps up with; a slow watcher loses
/// the oldest buffered states. `!Send` like [`IpcTransport`].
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

// ---------------------------------------------------------------------------
// liveness and cleanup
// ---------------------------------------------------------------------------

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum NodeLiveness {
    Alive,
    /// The process died without cleaning up; its resources are stale.
    Dead,
    /// Inaccessible or inconsistent (iceoryx2 could not tell).
    Unknown,
}

#[derive(Clone, Debug, PartialEq, Eq)]
pub struct NodeInfo {
    /// Node name (`world`, `coordinator`, `agent-3`, `watcher-…`), empty if
    /// its details could not be read.
    pub name: String,
    /// Process id, if known.
    pub pid: Option<i32>,
    pub state: NodeLiveness,
}

fn list_nodes_with<S: Service>(config: &Config) -> Result<Vec<NodeInfo>, TransportError> {
    let mut out = Vec::new();
    Node::<S>::list(config, |state| {
        let info = match &state {
            NodeState::Alive(v) => node_info(v.details(), NodeLiveness::Alive),
            NodeState::Dead(v) => node_info(v.details(), NodeLiveness::Dead),
            NodeState::Inaccessible(_) | NodeState::Undefined(_) => NodeInfo {
                name: String::new(),
                pid: None,
                state: NodeLiveness::Unknown,
            },
        };
        out.push(info);
        CallbackProgression::Continue
    })
    .map_err(|e| TransportError::Liveness {
        source: Box::new(e),
    })?;
    Ok(out)
}

/// Whether a live node of the config's run has details that `matches` (stops at
/// the first).
pub(crate) fn any_alive_node<S: Service>(
    config: &Config,
    mut matches: impl FnMut(Option<&iceoryx2::node::NodeDetails>) -> bool,
) -> Result<bool, TransportError> {
    let mut found = false;
    Node::<S>::list(config, |state| {
        if let NodeState::Alive(v) = &state {
            if matches(v.details().as_ref()) {
                found = true;
                return CallbackProgression::Stop;
            }
        }
        CallbackProgression::Continue
    })
    .map_err(|e| TransportError::Liveness {
        source: Box::new(e),
    })?;
    Ok(found)
}

fn node_info(details: &Option<iceoryx2::node::NodeDetails>, state: NodeLiveness) -> NodeInfo {
    match details {
        Some(d) => NodeInfo {
            name: d.name().as_str().to_string(),
            pid: Some(d.process_id().value()),
            state,
        },
        None => NodeInfo {
            name: String::new(),
            pid: None,
            state,
        },
    }
}

/// Every iceoryx2 node of the run (alive, dead or unknown).
pub fn list_nodes(layout: &SwarmLayout) -> Result<Vec<NodeInfo>, TransportError> {
    list_prefix_nodes(&run_prefix(&layout.run_id))
}

/// Every iceoryx2 node of the run whose files begin with `prefix`.
pub fn list_prefix_nodes(prefix: &str) -> Result<Vec<NodeInfo>, TransportError> {
    list_nodes_with::<service::Ipc>(&prefix_config(prefix, &IpcOptions::default())?)
}

/// The nodes of the run whose process died without cleaning up (e.g. a
/// killed agent: look for `agent-<i>`).
pub fn dead_nodes(layout: &SwarmLayout) -> Result<Vec<NodeInfo>, TransportError> {
    Ok(list_nodes(layout)?
        .into_iter()
        .filter(|n| n.state == NodeLiveness::Dead)
        .collect())
}

/// Result of [`cleanup_dead_nodes`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct CleanupReport {
    pub cleaned: usize,
    pub failed: usize,
}

/// Removes the stale resources of every dead node of the run (and removes the
/// dead nodes from the services they had opened). Call once, from one process
/// (the coordinator), e.g. before spawning or after a peer was killed.
pub fn cleanup_dead_nodes(layout: &SwarmLayout) -> Result<CleanupReport, TransportError> {
    cleanup_prefix_dead_nodes(&run_prefix(&layout.run_id))
}

/// [`cleanup_dead_nodes`] of the run whose files begin with `prefix`.
fn cleanup_prefix_dead_nodes(prefix: &str) -> Result<CleanupReport, TransportError> {
    let config = prefix_config(prefix, &IpcOptions::default())?;
    let mut dead = Vec::new();
    Node::<service::Ipc>::list(&config, |state| {
        if let NodeState::Dead(v) = state {
            dead.push(v);
        }
        CallbackProgression::Continue
    })
    .map_err(|e| TransportError::Liveness {
        source: Box::new(e),
    })?;
    let mut report = CleanupReport::default();
    for v in dead {
        let id = v.id().to_string();
        match v.blocking_remove_stale_resources(Duration::from_secs(1)) {
            Ok(()) => report.cleaned += 1,
            Err(e) => {
                tracing::warn!(node = %id, error = ?e, "dead node cleanup failed");
                report.failed += 1;
            }
        }
    }
    if report.cleaned + report.failed > 0 {
        tracing::info!(prefix, ?report, "cleaned up dead iceoryx2 nodes");
    }
    Ok(report)
}

/// Directories where iceoryx2 keeps the files of a run: the POSIX
/// shared-memory directory `/dev/shm` and the config's root path (on Linux
/// [`IPC_ROOT`], itself below `/dev/shm`).
pub fn resource_dirs(layout: &SwarmLayout) -> Result<Vec<PathBuf>, TransportError> {
    prefix_resource_dirs(&run_prefix(&layout.run_id))
}

fn prefix_resource_dirs(prefix: &str) -> Result<Vec<PathBuf>, TransportError> {
    let config = prefix_config(prefix, &IpcOptions::default())?;
    let root = PathBuf::from(config.global.root_path().to_string());
    let shm = PathBuf::from("/dev/shm");
    Ok(if root.starts_with(&shm) {
        vec![shm]
    } else {
        vec![shm, root]
    })
}

/// Every file or directory (below [`resource_dirs`]) belonging to the run,
/// i.e. whose name starts with the run prefix.
pub fn run_resources(layout: &SwarmLayout) -> Result<Vec<PathBuf>, TransportError> {
    prefix_resources(&run_prefix(&layout.run_id))
}

/// Every file or directory (below [`resource_dirs`]) whose name starts with `prefix`.
pub fn prefix_resources(prefix: &str) -> Result<Vec<PathBuf>, TransportError> {
    let mut out = Vec::new();
    for dir in prefix_resource_dirs(prefix)? {
        collect_prefixed(&dir, prefix, &mut out)?;
    }
    Ok(out)
}

fn collect_prefixed(
    dir: &Path,
    prefix: &str,
    out: &mut Vec<PathBuf>,
) -> Result<(), TransportError> {
    let entries = match std::fs::read_dir(dir) {
        Ok(e) => e,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(source) => {
            return Err(TransportError::Io {
                path: dir.display().to_string(),
                source,
            })
        }
    };
    for entry in entries.flatten() {
        let path = entry.path();
        let matches = entry
            .file_name()
            .to_str()
            .is_some_and(|n| n.starts_with(prefix));
        if matches {
            out.push(path);
        } else if entry.file_type().is_ok_and(|t| t.is_dir()) {
            collect_prefixed(&path, prefix, out)?;
        }
    }
    Ok(())
}

/// After a run: deletes every file of the run that is still left in `/dev/shm`
/// and `/tmp/iceoryx2` (normally nothing: iceoryx2 removes everything when the
/// last endpoint is dropped; leftovers come from killed processes). Refuses
/// while a node of the run is alive. Returns the number of paths deleted.
///
/// With no node alive nobody maps these files any more, so they are simply
/// deleted: iceoryx2's own dead-node clean-up ([`cleanup_dead_nodes`]) would
/// end the same way, but it first takes each dead node out of every service it
/// had opened, one service and one connection at a time; for a killed
/// coordinator of 70 agents (71 outboxes), with 4 busy loops beside the swarm,
/// the last process out spent seconds there (docs/RELIABILITY.md).
pub fn remove_run_resources(layout: &SwarmLayout) -> Result<usize, TransportError> {
    remove_prefix_resources(&run_prefix(&layout.run_id))
}

/// [`remove_run_resources`] of the run whose files begin with `prefix`.
pub fn remove_prefix_resources(prefix: &str) -> Result<usize, TransportError> {
    let alive: Vec<String> = list_prefix_nodes(prefix)?
        .into_iter()
        .filter(|n| n.state == NodeLiveness::Alive)
        .map(|n| n.name)
        .collect();
    if !alive.is_empty() {
        return Err(TransportError::RunActive { alive });
    }
    let node_dir = prefix_config(prefix, &IpcOptions::default())?
        .global
        .node_dir()
        .to_string();
    let node_dir = Path::new(&node_dir);
    let mut removed = 0;
    let mut last_parent: Option<PathBuf> = None;
    for path in prefix_resources(prefix)? {
        let r = if path.is_dir() {
            std::fs::remove_dir_all(&path)
        } else {
            std::fs::remove_file(&path)
        };
        match r {
            Ok(()) => removed += 1,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(source) => {
                return Err(TransportError::Io {
                    path: path.display().to_string(),
                    source,
                })
            }
        }
        // A node's files live in `nodes/<node id>/` (the directory itself is
        // not prefixed; they are listed together): drop the directory once the
        // listing moved past it (one attempt per directory, not per file).
        let parent = path.parent().map(Path::to_path_buf);
        if parent != last_parent {
            if let Some(done) = last_parent.take() {
                if done.parent() == Some(node_dir) {
                    let _ = std::fs::remove_dir(&done);
                }
            }
            last_parent = parent;
        }
    }
    if let Some(done) = last_parent {
        if done.parent() == Some(node_dir) {
            let _ = std::fs::remove_dir(&done);
        }
    }
    if removed > 0 {
        tracing::info!(prefix, removed, "removed leftover iceoryx2 files");
    }
    Ok(removed)
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared::transport::unique_run_id;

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

    fn frame(step: u32) -> HotFrame {
        HotFrame {
            kind: 7,
            module: 3,
            episode: 11,
            step,
            a: u64::MAX - u64::from(step),
            b: 0x0123_4567_89ab_cdef,
        }
    }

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
    fn hot_frames_round_trip_through_their_bytes() {
        let f = HotFrame {
            kind: 7,
            module: u32::MAX,
            episode: 3,
            step: 0x0102_0304,
            a: u64::MAX - 5,
            b: 0x1122_3344_5566_7788,
        };
        let b = encode_hot(&f);
        assert_eq!(decode_hot(&b), Some(f));
        assert_eq!(&b[12..16], &[4, 3, 2, 1]);
        assert_eq!(decode_hot(&b[..31]), None);
        assert_eq!(decode_hot(&[0u8; 33]), None);
    }

    #[test]
    fn run_prefixes() {
        assert_eq!(run_prefix("abc-1"), "rl-abc-1_");
        let long = "x".repeat(300);
        for id in [
            long.as_str(),
            "a_b",
            "a/b c",
            "ünïcode",
            "swarm-24103-18f077388ae1791d-0",
        ] {
            let p = run_prefix(id);
            assert!(p.len() <= 33, "{p}");
            assert!(p.starts_with("rl-") && p.ends_with('_'));
            assert!(!p[..p.len() - 1].contains('_'), "{p}");
            assert!(FileName::new(p.as_bytes()).is_ok(), "{p}");
        }
        // different ids that sanitize alike still differ
        assert_ne!(run_prefix("a_b"), run_prefix("a-b"));
        assert_ne!(run_prefix("a_b"), run_prefix("a/b"));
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
        let world = open(&l, Peer::World);
        assert!(!world.peer_connected(Peer::Agent(0)).unwrap());
        let agent = open(&l, Peer::Agent(0));
        assert!(world.peer_connected(Peer::Agent(0)).unwrap());
        drop(agent);
        assert!(!world.peer_connected(Peer::Agent(0)).unwrap());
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
                    "ipc::tests::child_agent",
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
                        .args(["--ignored", "--exact", "ipc::tests::child_agent"])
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
