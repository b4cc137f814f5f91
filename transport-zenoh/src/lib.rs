//! The swarm's transport over Zenoh (the `zenoh` crate 1.x): the same
//! [`Transport`](shared::transport::Transport) and
//! [`StateBroadcast`](shared::transport::StateBroadcast) as the iceoryx2 backend, between
//! processes on several hosts, over TCP (or TLS).
//!
//! # Topology
//!
//! Every endpoint is a Zenoh session in *peer* mode, with multicast scouting off and
//! explicit endpoints only. The coordinator listens (on the loopback unless asked for
//! another address); every other process connects to it and listens itself on the
//! address it reaches the coordinator from (port 0: any free port) when others must
//! reach it: the world-server always, the agents under [`Routes::Mesh`] only. Gossip to
//! the next hop tells each session the listening endpoints of the others, and Zenoh
//! opens the direct links (agent to world-server for the hot path, agent to agent under
//! the mesh). Nobody forwards for others.
//!
//! # Keys
//!
//! Everything of a run lives under `srmr/<run>/` (the run id made a safe key chunk,
//! [`keys::run_chunk`]): the inbox of each peer `srmr/<run>/in/<peer>`, the liveliness
//! tokens `srmr/<run>/alive/<peer>/<epoch>`, the world's state broadcast
//! `srmr/<run>/state` and its newest state `srmr/<run>/state-last` (a queryable, for
//! observers that start late); joining agents ask `srmr/join/<run>` ([`join`]).
//!
//! # Messages
//!
//! Each sample carries a header written by the sending endpoint ([`wire`]): the sender,
//! the epoch of its endpoint, the epoch of the receiving endpoint it was meant for and a
//! sequence number. The receiver refuses (and counts, [`ZenohTransport::refused`])
//! samples from outside the layout or against its routes, from an endpoint older than
//! the newest it knows of that peer, and samples meant for an earlier endpoint of its
//! own peer: after an agent rejoined, whatever its predecessor (or the others, for the
//! predecessor) still had on the way is refused. The sender is the sending endpoint's
//! word: a process of this crate cannot send in another peer's name, a hostile program
//! on a host the run's network reaches could (see "Who may join" in the README: TLS
//! with client certificates closes the network to others).
//!
//! # Liveness and epochs
//!
//! An endpoint's epoch is the time of its opening in nanoseconds (a joining agent's is
//! given by the coordinator); a newer endpoint of a peer has a greater epoch. Each
//! endpoint holds a liveliness token for as long as its session lives; a link that drops
//! takes its tokens with it once its lease ([`ZenohOptions::lease`]) runs out. A peer is
//! alive while the token of its newest endpoint is; an endpoint that sees a newer
//! endpoint of its own peer is out of the run ([`TransportError::Superseded`]
//! (shared::transport::TransportError::Superseded) from every call).
//!
//! # Flow control
//!
//! As in the iceoryx2 backend, an inbox has room for [`hot_buffer_size`] hot frames and
//! [`ctrl_buffer_size`] control messages from each sender
//! (shared::transport). The sender counts what it sent, the receiver acknowledges
//! what the application took (once half the room is used: one small sample per many
//! messages); a sender whose receiver's room is used up waits up to its send timeout,
//! then fails with `ReceiverFull`. Nothing is dropped silently while the links hold.
//!
//! [`Routes::Mesh`]: shared::transport::Routes::Mesh
//! [`hot_buffer_size`]: shared::transport::hot_buffer_size
//! [`ctrl_buffer_size`]: shared::transport::ctrl_buffer_size

pub mod child;
pub mod join;
pub mod keys;
mod live;
pub mod net;
mod session;
mod transport;
mod watcher;
pub mod wire;

pub use child::{zenoh_options, ArgsError};
pub use live::PeerState;
pub use session::{epoch_now, open_session, session_config, ZenohOptions};
pub use transport::{LiveHandle, ZenohTransport};
pub use watcher::ZenohStateWatcher;

use shared::transport::{Peer, Routes, SwarmLayout};

/// Whether `me`'s endpoint listens (others open links to it): the world-server and the
/// coordinator always, agents only when agents talk to each other.
pub fn listens(layout: &SwarmLayout, me: Peer) -> bool {
    match me {
        Peer::World | Peer::Coordinator => true,
        Peer::Agent(_) => layout.routes == Routes::Mesh,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared::transport::{StateBroadcast, StateObserver, Transport, TransportError};
    use std::sync::Arc;
    use std::time::Duration;
    use zenoh::Wait;

    /// A swarm on Zenoh for the contract: a hub session (the coordinator's place in a
    /// run) listens on the loopback; every endpoint connects to it.
    #[derive(Clone)]
    struct ZenohFabric {
        layout: SwarmLayout,
        hub: String,
        send_timeout: Duration,
    }

    struct Hub(Arc<zenoh::Session>);

    impl Drop for Hub {
        fn drop(&mut self) {
            let _ = self.0.close().wait();
        }
    }

    fn hub() -> (Hub, String) {
        let o = ZenohOptions {
            listen: vec!["tcp/127.0.0.1:0".into()],
            ..ZenohOptions::default()
        };
        let s = open_session(&o).expect("the hub's session");
        let at = s
            .info()
            .locators()
            .wait()
            .first()
            .expect("the hub listens")
            .to_string();
        (Hub(Arc::new(s)), at)
    }

    fn options(f: &ZenohFabric, me: Peer) -> ZenohOptions {
        ZenohOptions {
            connect: vec![f.hub.clone()],
            listen: if listens(&f.layout, me) {
                vec!["tcp/127.0.0.1:0".into()]
            } else {
                vec![]
            },
            send_timeout: f.send_timeout,
            ..ZenohOptions::default()
        }
    }

    impl shared::transport::contract::Fabric for ZenohFabric {
        type T = ZenohTransport;
        type W = ZenohStateWatcher;
        type Guard = Hub;
        const SYNCHRONOUS: bool = false;

        fn new(layout: &SwarmLayout, send_timeout: Duration) -> (Self, Hub) {
            let (h, at) = hub();
            (
                ZenohFabric {
                    layout: layout.clone(),
                    hub: at,
                    send_timeout,
                },
                h,
            )
        }

        fn open(&self, me: Peer) -> Result<ZenohTransport, TransportError> {
            ZenohTransport::open(&self.layout, me, &options(self, me))
        }

        fn watch(&self) -> Result<ZenohStateWatcher, TransportError> {
            ZenohStateWatcher::open(&self.layout.run_id, &options(self, Peer::Agent(0)))
        }
    }

    mod contract {
        shared::contract_tests!(super::ZenohFabric, shared::transport::unique_run_id);
    }

    /// A slow observer keeps only the newest states (the contract checks the order; this
    /// the exact bound, once everything published has arrived).
    #[test]
    fn a_slow_observer_keeps_the_newest_states() {
        use shared::transport::contract::Fabric;
        let layout = SwarmLayout::new(shared::transport::unique_run_id("z-ring"), 1, 1024);
        let (f, _hub) = ZenohFabric::new(&layout, Duration::from_secs(1));
        let mut world = f.open(Peer::World).expect("world");
        let mut w = f.watch().expect("watch");
        for i in 0..20u8 {
            world.publish_state(&[i; 10]).expect("publish");
        }
        let t0 = std::time::Instant::now();
        while w.received() < 20 {
            assert!(t0.elapsed() < Duration::from_secs(5), "{}", w.received());
            std::thread::sleep(Duration::from_millis(2));
        }
        let mut seen = Vec::new();
        while let Some(s) = w.try_next().expect("try_next") {
            seen.push(s[0]);
        }
        let keep = shared::transport::STATE_BUFFER_SIZE as u8;
        assert_eq!(seen, (20 - keep..20).collect::<Vec<_>>());
    }

    /// A newer endpoint of a peer supersedes the older one: whatever the old one still
    /// sends is refused; where the two are linked (agents listen under the mesh routes)
    /// the old one is told, and every call of it fails.
    #[test]
    fn a_newer_endpoint_supersedes_the_older() {
        use shared::transport::contract::Fabric;
        use shared::transport::{Incoming, Received};
        let ctrl = |from: Peer, bytes: &[u8]| {
            Some(Received {
                from,
                msg: Incoming::Ctrl(bytes.to_vec()),
            })
        };
        for routes in [Routes::Star, Routes::Mesh] {
            let run = shared::transport::unique_run_id("z-epoch");
            let layout = SwarmLayout::new(run, 2, 1024).with_routes(routes);
            let (f, _hub) = ZenohFabric::new(&layout, Duration::from_secs(1));
            let mut world = f.open(Peer::World).expect("world");
            let mut old = f.open(Peer::Agent(1)).expect("old agent");
            old.send_ctrl(Peer::World, b"old").expect("send");
            let got = world.recv(Duration::from_secs(5)).expect("recv");
            assert_eq!(got, ctrl(Peer::Agent(1), b"old"));
            let mut new = f.open(Peer::Agent(1)).expect("new agent");
            assert!(new.epoch() > old.epoch());
            new.send_ctrl(Peer::World, b"new").expect("send");
            let got = world.recv(Duration::from_secs(5)).expect("recv");
            assert_eq!(got, ctrl(Peer::Agent(1), b"new"));
            // What the old endpoint still puts (its link healed) is refused.
            let before = world.refused();
            old.put(Peer::World, wire::Kind::Ctrl, world.epoch(), b"late")
                .expect("put");
            let t0 = std::time::Instant::now();
            while world.refused() == before {
                assert!(t0.elapsed() < Duration::from_secs(5), "not refused");
                std::thread::sleep(Duration::from_millis(2));
            }
            assert_eq!(world.try_recv().expect("try_recv"), None);
            // The world sends to the new endpoint only.
            world.send_ctrl(Peer::Agent(1), b"to new").expect("send");
            let got = new.recv(Duration::from_secs(5)).expect("recv");
            assert_eq!(got, ctrl(Peer::World, b"to new"));
            if routes == Routes::Mesh {
                let t0 = std::time::Instant::now();
                let err = loop {
                    match old.recv(Duration::from_millis(20)) {
                        Err(e) => break e,
                        Ok(m) => {
                            assert_eq!(m, None, "the old endpoint got a message");
                            assert!(t0.elapsed() < Duration::from_secs(5), "never told");
                        }
                    }
                };
                assert!(
                    matches!(
                        err,
                        TransportError::Superseded {
                            peer: Peer::Agent(1),
                            ..
                        }
                    ),
                    "{err}"
                );
                assert!(old.send_ctrl(Peer::World, b"stale").is_err());
            } else {
                assert_eq!(old.recv(Duration::from_millis(50)).expect("recv"), None);
            }
        }
    }
}
