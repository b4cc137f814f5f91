//! An endpoint's outboxes, one per peer it sends to: the send with its waits and
//! errors, and the connection probe that keeps what was sent receivable.
//!
//! # Start-up and shut-down
//!
//! A send to a peer whose inbox does not exist yet fails with
//! [`TransportError::NotConnected`] (use [`Transport::wait_connected`](shared::transport::Transport::wait_connected)). A
//! subtle iceoryx2 property: a receiver connects to a new publisher only when
//! it next receives; if the publisher is dropped before that, everything it
//! sent is lost silently. Therefore, after the first delivery to a peer, the
//! endpoint sends it a tiny internal probe ([`FLAG_PROBE`]); the peer's next drain
//! connects to all of the sender's ports and answers ([`FLAG_PROBE_ACK`](crate::FLAG_PROBE_ACK)). Dropping an
//! endpoint (or [`IpcTransport::close`](crate::IpcTransport::close)) waits up to [`IpcOptions::linger`] for the
//! answers of live peers that have not confirmed yet (normally none: they
//! confirmed long before). Probes and answers never reach the application.

use std::time::{Duration, Instant};

use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::{BackpressureAction, BackpressureInfo, SendError};
use iceoryx2::prelude::*;
use shared::transport::{Peer, SwarmLayout, TransportError};

use crate::config::IpcOptions;
use crate::header::{peer_code, MsgHeader, FLAG_HOT, FLAG_PROBE, HOT_BYTES};
use crate::limits::{
    inbox_service_names, mail_service_name, shard_event, EVENT_MAIL, INITIAL_CTRL_SLICE,
    LOANED_SAMPLES,
};
use crate::open::{open_inbox_services, port_err, slice_allocation, InboxServices};

/// The sending side of an endpoint towards one peer.
pub(crate) struct Outbox<S: Service> {
    /// The peer this outbox sends to.
    pub(crate) to: Peer,
    /// [`peer_code`] of the endpoint's owner, the sender of every message.
    sender: u32,
    /// How long a send waits for room.
    send_timeout: Duration,
    mail: Publisher<S, [u8], MsgHeader>,
    notifier: Notifier<S>,
    /// The event id of our shard of the peer's inbox (a message is in that shard).
    event: EventId,
    services: InboxServices<S>,
    next_seq: u64,
    delivered: bool,
    /// An application message was delivered (internal answers do not count).
    app_delivered: bool,
    /// A probe was sent after the first delivery.
    probe_sent: bool,
    /// The receiver acknowledged a probe: it is connected to all our ports,
    /// so what we send stays receivable even after we exit.
    pub(crate) confirmed: bool,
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

impl<S: Service> Outbox<S> {
    /// `me`'s outbox to `to`'s inbox (opening its services).
    pub(crate) fn open(
        node: &Node<S>,
        layout: &SwarmLayout,
        me: Peer,
        to: Peer,
        options: &IpcOptions,
        deadline: Instant,
    ) -> Result<Self, TransportError> {
        let services = open_inbox_services(node, layout, to, Some(me), deadline)?;
        let shard = services.shards[0];
        let (mail_n, wake_n) = (mail_service_name(to, shard), inbox_service_names(to).1);
        let initial = layout.max_ctrl_bytes.clamp(HOT_BYTES, INITIAL_CTRL_SLICE);
        let mail = services.mail[0]
            .publisher_builder()
            .max_loaned_samples(LOANED_SAMPLES)
            .initial_max_slice_len(initial)
            .allocation_strategy(slice_allocation(layout.max_ctrl_bytes, initial))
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
        Ok(Outbox {
            to,
            sender: peer_code(me),
            send_timeout: options.send_timeout,
            mail,
            notifier,
            event: EventId::new(shard_event(shard)),
            services,
            next_seq: 0,
            delivered: false,
            app_delivered: false,
            probe_sent: false,
            confirmed: false,
        })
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

    /// Sends one message with `attempt` (loan, write, send; returns the number of
    /// recipients) and does the bookkeeping.
    ///
    /// A send reaching nobody although the peer's subscribers exist means the
    /// peer opened its inbox but has not received yet (its subscriber did not
    /// connect to us) and the buffer is already full: iceoryx2 then drops the
    /// sample instead of applying backpressure. We retry (waking the peer) for
    /// up to `send_timeout`, like a full buffer, then report `ReceiverFull`.
    fn send_with(
        &mut self,
        flags: u32,
        event: EventId,
        mut attempt: impl FnMut(&mut Self, MsgHeader) -> Result<usize, TransportError>,
    ) -> Result<(), TransportError> {
        let (to, sender, timeout) = (self.to, self.sender, self.send_timeout);
        let start = Instant::now();
        let mut nap = Duration::from_micros(50);
        loop {
            let header = MsgHeader {
                sender,
                flags,
                seq: self.next_seq,
            };
            let recipients = attempt(self, header)?;
            if recipients > 0 {
                self.delivered = true;
                self.app_delivered |= flags == 0 || flags == FLAG_HOT;
                self.next_seq += 1;
                return self
                    .notifier
                    .notify_with_custom_event_id(event)
                    .map(|_| ())
                    .map_err(|e| TransportError::Send {
                        to,
                        what: "notify",
                        source: Box::new(e),
                    });
            }
            let receiver_exists = self.services.mail[0]
                .dynamic_config()
                .number_of_subscribers()
                > 0;
            if !receiver_exists {
                return Err(if self.delivered {
                    TransportError::PeerGone { peer: to }
                } else {
                    TransportError::NotConnected { to }
                });
            }
            let waited = start.elapsed();
            if waited >= timeout {
                return Err(TransportError::ReceiverFull { to, waited });
            }
            let _ = self.notifier.notify();
            std::thread::sleep(nap.min(timeout - waited));
            nap = (nap * 2).min(Duration::from_millis(5));
        }
    }

    /// Sends `bytes` with header flags `flags` (0: an application's control message,
    /// [`FLAG_HOT`]: an encoded hot frame, else the transport's own).
    pub(crate) fn send(&mut self, flags: u32, bytes: &[u8]) -> Result<(), TransportError> {
        let (to, waited) = (self.to, self.send_timeout);
        self.send_with(flags, self.event, |ob, header| {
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

    /// After the first delivery, asks the peer to confirm its connection.
    #[inline]
    pub(crate) fn probe_once(&mut self) {
        if !self.probe_sent && !self.confirmed {
            self.send_probe();
        }
    }

    #[cold]
    fn send_probe(&mut self) {
        match self.send(FLAG_PROBE, &[]) {
            Ok(()) => self.probe_sent = true,
            Err(e) => {
                tracing::debug!(peer = %self.to, error = %e, "connection probe not sent, will retry")
            }
        }
    }

    /// Whether an application message was delivered that the receiver has not confirmed
    /// it can still receive once we are gone.
    pub(crate) fn unconfirmed(&self) -> bool {
        self.app_delivered && !self.confirmed
    }

    /// Whether the peer's endpoint is currently open (its inbox subscribers and
    /// listener exist). Cheap: reads the services' dynamic configs.
    pub(crate) fn peer_connected(&self) -> bool {
        self.services.mail[0]
            .dynamic_config()
            .number_of_subscribers()
            > 0
            && self.services.wake.dynamic_config().number_of_listeners() > 0
    }
}
