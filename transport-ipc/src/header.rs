//! What every inbox message carries besides its payload: the [`MsgHeader`], the peer
//! codes it names senders by, the flags of the transport's own messages, and the bytes of
//! a hot frame.
//!
//! # Senders
//!
//! Every message carries a [`MsgHeader`] written by the sending endpoint: its
//! own peer code, flags and a per-pair sequence number. The receiving endpoint
//! keeps the sender with each queued message and returns it with the message
//! ([`Received::from`](shared::transport::Received::from)), so the application can
//! refuse a message in another peer's name. The header is written by the sending
//! process into shared memory it can write: this guards against a process that uses
//! this crate, not against one that writes the run's shared memory directly.

use iceoryx2::prelude::*;
use shared::transport::{HotFrame, Peer};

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
    /// The sender's peer code (agent `i`: `i`; the world `u32::MAX`, the coordinator
    /// `u32::MAX - 1`).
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

pub(crate) fn peer_code(p: Peer) -> u32 {
    match p {
        Peer::World => u32::MAX,
        Peer::Coordinator => u32::MAX - 1,
        Peer::Agent(i) => i,
    }
}

pub(crate) fn code_peer(code: u32) -> Peer {
    match code {
        u32::MAX => Peer::World,
        c if c == u32::MAX - 1 => Peer::Coordinator,
        i => Peer::Agent(i),
    }
}

/// The index of peer `p` in the per-peer vectors of a layout of `agents` agents: agents
/// first, then the world, then the coordinator; `None` for an agent beyond the layout.
pub(crate) fn peer_slot(agents: u32, p: Peer) -> Option<usize> {
    match p {
        Peer::Agent(i) if i < agents => Some(i as usize),
        Peer::Agent(_) => None,
        Peer::World => Some(agents as usize),
        Peer::Coordinator => Some(agents as usize + 1),
    }
}

/// [`peer_slot`] of the peer a header's sender code names.
pub(crate) fn code_slot(agents: u32, code: u32) -> Option<usize> {
    peer_slot(agents, code_peer(code))
}

#[cfg(test)]
mod tests {
    use super::*;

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
}
