//! The contract every transport backend keeps, as tests: each function here is one rule,
//! run against a backend by [`contract_tests!`](crate::contract_tests) (the iceoryx2 and
//! the in-memory backends run all of them; a new backend adds one line).
//!
//! The rules: messages arrive whole and in each sender's order across both kinds; the
//! receiver learns who sent each one; sizes over the limit and routes the layout does not
//! allow are refused before anything is sent; a receiver that is not there yet or went
//! away is told apart; a full inbox makes the sender wait up to its send timeout, then
//! fail, never drop silently; waits block without spinning and keep their timeouts; the
//! state broadcast is lossy and never blocks the world; the liveness of peers is seen.

use std::time::{Duration, Instant};

use super::STATE_BUFFER_SIZE;
use super::{
    HotFrame, Incoming, Peer, Received, Routes, StateBroadcast, StateObserver, SwarmLayout,
    Transport, TransportError,
};

/// A backend under test: a swarm of one layout whose endpoints the tests open (possibly
/// on other threads: the fabric is cloned into them).
pub trait Fabric: Clone + Send + 'static {
    type T: Transport + StateBroadcast;
    type W: StateObserver;
    /// Whatever must outlive every endpoint of the test (the iceoryx2 backend removes the
    /// run's files when it is dropped).
    type Guard;
    /// A fresh swarm of `layout`; a full inbox makes a send wait at most `send_timeout`.
    fn new(layout: &SwarmLayout, send_timeout: Duration) -> (Self, Self::Guard);
    fn open(&self, me: Peer) -> Result<Self::T, TransportError>;
    /// A new observer of the world's state broadcast.
    fn watch(&self) -> Result<Self::W, TransportError>;
    /// Whether what one endpoint does (opening, closing, publishing a state) is seen by
    /// the others at once (shared memory, in-process queues), or only shortly after (a
    /// network: the news travels). The rules about the others' view (liveness, what an
    /// observer holds) then hold within a few seconds instead of at once; a network
    /// backend tests the exact bound of its observers' buffers itself.
    const SYNCHRONOUS: bool = true;
    /// Whether a sender's hot frames and control messages share one queue at the
    /// receiver, of [`super::hot_buffer_size`] + [`super::ctrl_buffer_size`] messages in
    /// the order sent (the iceoryx2 backend: one service per inbox, since every service
    /// costs each of its users descriptors), rather than a queue each (then control
    /// messages keep their room however many hot frames wait).
    const SHARED_ROOM: bool = false;
}

/// `cond` holds now (a synchronous backend), or within [`WAIT`] (see
/// [`Fabric::SYNCHRONOUS`]).
fn holds<F: Fabric>(what: &str, mut cond: impl FnMut() -> bool) {
    let deadline = Instant::now() + if F::SYNCHRONOUS { Duration::ZERO } else { WAIT };
    loop {
        if cond() {
            return;
        }
        assert!(Instant::now() < deadline, "{what}");
        std::thread::sleep(Duration::from_millis(2));
    }
}

/// Generates one `#[test]` per contract rule for backend `$fabric` (a [`Fabric`]) whose
/// layouts get run ids from `$run_id` (a `fn(&str) -> String`).
#[macro_export]
macro_rules! contract_tests {
    ($fabric:ty, $run_id:expr) => {
        $crate::contract_tests!(@each $fabric, $run_id;
            round_trip_and_limits, order_per_sender_across_kinds, reports_the_sender,
            ping_pong_between_threads, recv_keeps_its_timeout, absent_and_gone_peers,
            full_inbox_fails_after_the_send_timeout, wait_connected,
            state_broadcast_is_lossy_and_never_blocks, mesh_routes_let_agents_talk);
    };
    (@each $fabric:ty, $run_id:expr; $($rule:ident),*) => {
        $(
            #[test]
            fn $rule() {
                $crate::transport::contract::$rule::<$fabric>($run_id);
            }
        )*
    };
}

const WAIT: Duration = Duration::from_secs(5);

/// A hot frame whose fields all say something (`step` and `a` differ per frame), for
/// the backends' own tests too.
pub fn frame(step: u32) -> HotFrame {
    HotFrame {
        kind: 7,
        module: 3,
        episode: 11,
        step,
        a: u64::MAX - u64::from(step),
        b: 0x0123_4567_89ab_cdef,
    }
}

fn swarm<F: Fabric>(
    run_id: fn(&str) -> String,
    tag: &str,
    agents: u32,
    max: usize,
) -> (F, F::Guard, SwarmLayout) {
    let l = SwarmLayout::new(run_id(tag), agents, max);
    let (f, g) = F::new(&l, Duration::from_secs(1));
    (f, g, l)
}

fn open<F: Fabric>(f: &F, me: Peer) -> F::T {
    f.open(me)
        .unwrap_or_else(|e| panic!("opening {me}'s endpoint: {e}"))
}

/// The next message and its sender within [`WAIT`], or a panic.
fn received<T: Transport>(t: &mut T) -> Received {
    t.recv(WAIT)
        .expect("recv")
        .unwrap_or_else(|| panic!("{} got nothing within {WAIT:?}", t.me()))
}

/// The next message within [`WAIT`], or a panic.
fn next<T: Transport>(t: &mut T) -> Incoming {
    received(t).msg
}

/// Hot frames and control messages both ways, arriving whole; the size limit and the
/// routes are enforced before anything is sent.
pub fn round_trip_and_limits<F: Fabric>(run_id: fn(&str) -> String) {
    let (f, _g, l) = swarm::<F>(run_id, "contract-rt", 2, 64 * 1024);
    let mut world = open(&f, Peer::World);
    let mut agent = open(&f, Peer::Agent(1));
    agent.send_hot(Peer::World, &frame(1)).expect("send");
    assert_eq!(next(&mut world), Incoming::Hot(frame(1)));
    world.send_ctrl(Peer::Agent(1), b"reset").expect("send");
    assert_eq!(next(&mut agent), Incoming::Ctrl(b"reset".to_vec()));
    world.send_ctrl(Peer::Agent(1), b"").expect("send");
    assert_eq!(next(&mut agent), Incoming::Ctrl(vec![]));
    for len in [5000, l.max_ctrl_bytes - 1, l.max_ctrl_bytes] {
        let msg: Vec<u8> = (0..len).map(|i| (i * 31 % 251) as u8).collect();
        agent.send_ctrl(Peer::World, &msg).expect("send");
        assert_eq!(next(&mut world), Incoming::Ctrl(msg));
    }
    let err = agent
        .send_ctrl(Peer::World, &vec![0; l.max_ctrl_bytes + 1])
        .expect_err("too large");
    assert!(
        matches!(err, TransportError::MessageTooLarge { len, max } if len == l.max_ctrl_bytes + 1 && max == l.max_ctrl_bytes),
        "{err}"
    );
    assert!(
        matches!(
            agent.send_hot(Peer::Agent(0), &frame(0)),
            Err(TransportError::NotRoutable { .. })
        ),
        "agents do not talk to each other under the star routes"
    );
    assert!(matches!(
        world.send_hot(Peer::Agent(9), &frame(0)),
        Err(TransportError::UnknownPeer { .. })
    ));
    assert!(matches!(
        world.send_hot(Peer::World, &frame(0)),
        Err(TransportError::NotRoutable { .. })
    ));
    assert_eq!(
        world.try_recv().expect("try_recv"),
        None,
        "nothing refused arrived"
    );
}

/// One sender's messages arrive in the order it sent them, hot frames and control
/// messages interleaved; senders do not block each other.
pub fn order_per_sender_across_kinds<F: Fabric>(run_id: fn(&str) -> String) {
    let (f, _g, _l) = swarm::<F>(run_id, "contract-order", 1, 256);
    let mut world = open(&f, Peer::World);
    let mut coord = open(&f, Peer::Coordinator);
    let mut agent = open(&f, Peer::Agent(0));
    let mut expected = Vec::new();
    for i in 0..12u32 {
        if i % 3 == 0 {
            agent
                .send_ctrl(Peer::World, &i.to_le_bytes())
                .expect("send");
            expected.push(Incoming::Ctrl(i.to_le_bytes().to_vec()));
        } else {
            agent.send_hot(Peer::World, &frame(i)).expect("send");
            expected.push(Incoming::Hot(frame(i)));
        }
        coord.send_hot(Peer::World, &frame(1000 + i)).expect("send");
    }
    let (mut from_agent, mut from_coord) = (Vec::new(), 0);
    while let Some(r) = world.recv(Duration::from_millis(200)).expect("recv") {
        let m = r.msg;
        match &m {
            Incoming::Hot(f) if f.step >= 1000 => {
                assert_eq!(f.step, 1000 + from_coord);
                from_coord += 1;
            }
            _ => from_agent.push(m),
        }
    }
    assert_eq!(from_agent, expected);
    assert_eq!(from_coord, 12);
}

/// The receiver learns the sender of every message from the sending endpoint, whatever
/// the payload claims.
pub fn reports_the_sender<F: Fabric>(run_id: fn(&str) -> String) {
    let (f, _g, _l) = swarm::<F>(run_id, "contract-sender", 3, 256);
    let mut world = open(&f, Peer::World);
    let mut coord = open(&f, Peer::Coordinator);
    let mut a0 = open(&f, Peer::Agent(0));
    let mut a2 = open(&f, Peer::Agent(2));
    let forged = HotFrame {
        module: 0,
        ..frame(1)
    };
    a2.send_hot(Peer::World, &forged).expect("send");
    a0.send_hot(Peer::World, &frame(2)).expect("send");
    coord.send_ctrl(Peer::World, b"c").expect("send");
    a2.send_ctrl(Peer::World, b"x").expect("send");
    let mut got = Vec::new();
    while let Some(r) = world.recv(Duration::from_millis(200)).expect("recv") {
        got.push((r.from, r.msg));
    }
    let of = |p: Peer| -> Vec<Incoming> {
        got.iter()
            .filter(|(s, _)| *s == p)
            .map(|(_, m)| m.clone())
            .collect()
    };
    assert_eq!(
        of(Peer::Agent(2)),
        vec![Incoming::Hot(forged), Incoming::Ctrl(b"x".to_vec())]
    );
    assert_eq!(of(Peer::Agent(0)), vec![Incoming::Hot(frame(2))]);
    assert_eq!(of(Peer::Coordinator), vec![Incoming::Ctrl(b"c".to_vec())]);
    world.send_hot(Peer::Agent(0), &frame(3)).expect("send");
    let deadline = Instant::now() + WAIT;
    let m = loop {
        if let Some(m) = a0.try_recv().expect("try_recv") {
            break m;
        }
        assert!(Instant::now() < deadline, "nothing arrived");
        std::thread::sleep(Duration::from_millis(1));
    };
    assert_eq!(
        m,
        Received {
            from: Peer::World,
            msg: Incoming::Hot(frame(3))
        }
    );
    assert_eq!(a0.try_recv().expect("try_recv"), None);
}

/// A thousand round trips between two threads, each endpoint on its own thread.
pub fn ping_pong_between_threads<F: Fabric>(run_id: fn(&str) -> String) {
    let (f, _g, _l) = swarm::<F>(run_id, "contract-threads", 1, 1024);
    let f2 = f.clone();
    let (ready_tx, ready_rx) = std::sync::mpsc::channel();
    let t = std::thread::spawn(move || {
        let mut agent = open(&f2, Peer::Agent(0));
        ready_tx.send(()).expect("ready");
        for _ in 0..1000 {
            match next(&mut agent) {
                Incoming::Hot(f) => agent
                    .send_hot(
                        Peer::World,
                        &HotFrame {
                            step: f.step + 1,
                            ..f
                        },
                    )
                    .expect("send"),
                other => panic!("agent got {other:?}"),
            }
        }
        match next(&mut agent) {
            Incoming::Ctrl(b) => assert_eq!(b, b"bye"),
            other => panic!("agent got {other:?}"),
        }
    });
    let mut world = open(&f, Peer::World);
    ready_rx.recv().expect("ready");
    assert!(world.wait_connected(Peer::Agent(0), WAIT).expect("wait"));
    for i in 0..1000 {
        world.send_hot(Peer::Agent(0), &frame(i * 2)).expect("send");
        assert_eq!(
            next(&mut world),
            Incoming::Hot(HotFrame {
                step: i * 2 + 1,
                ..frame(i * 2)
            })
        );
    }
    world.send_ctrl(Peer::Agent(0), b"bye").expect("send");
    t.join().expect("the agent thread");
}

/// `recv` with nothing to receive returns `None` after its timeout, not much later.
pub fn recv_keeps_its_timeout<F: Fabric>(run_id: fn(&str) -> String) {
    let (f, _g, _l) = swarm::<F>(run_id, "contract-timeout", 1, 128);
    let mut world = open(&f, Peer::World);
    for timeout in [
        Duration::ZERO,
        Duration::from_millis(30),
        Duration::from_millis(250),
    ] {
        let t0 = Instant::now();
        assert_eq!(world.recv(timeout).expect("recv"), None);
        let took = t0.elapsed();
        assert!(took >= timeout, "{took:?} < {timeout:?}");
        assert!(
            took < timeout + Duration::from_millis(100),
            "{took:?} for {timeout:?}"
        );
    }
}

/// A peer that never opened is `NotConnected`; one that opened is alive and reachable;
/// once it is gone it is not alive and a send says `PeerGone`.
pub fn absent_and_gone_peers<F: Fabric>(run_id: fn(&str) -> String) {
    let (f, _g, _l) = swarm::<F>(run_id, "contract-gone", 1, 128);
    let mut world = open(&f, Peer::World);
    assert!(!world.peer_alive(Peer::Agent(0)).expect("alive?"));
    let err = world
        .send_hot(Peer::Agent(0), &frame(0))
        .expect_err("absent");
    assert!(
        matches!(err, TransportError::NotConnected { to: Peer::Agent(0) }),
        "{err}"
    );
    assert!(err.is_absent_peer());
    let mut agent = open(&f, Peer::Agent(0));
    holds::<F>("the world sees the agent alive", || {
        world.peer_alive(Peer::Agent(0)).expect("alive?")
    });
    holds::<F>("the agent sees the world alive", || {
        agent.peer_alive(Peer::World).expect("alive?")
    });
    world.send_hot(Peer::Agent(0), &frame(1)).expect("send");
    assert_eq!(next(&mut agent), Incoming::Hot(frame(1)));
    drop(agent);
    holds::<F>("the world sees the agent gone", || {
        !world.peer_alive(Peer::Agent(0)).expect("alive?")
    });
    let err = world.send_ctrl(Peer::Agent(0), b"x").expect_err("gone");
    assert!(
        matches!(
            err,
            TransportError::PeerGone {
                peer: Peer::Agent(0)
            }
        ),
        "{err}"
    );
    world.clear_dead_peers().expect("clearing dead peers");
    let mut again = open(&f, Peer::Agent(0));
    world
        .send_hot(Peer::Agent(0), &frame(2))
        .expect("send to the new endpoint");
    assert_eq!(next(&mut again), Incoming::Hot(frame(2)));
}

/// A full inbox makes the sender wait up to its send timeout, then fail with
/// `ReceiverFull`; nothing is dropped or overwritten, control messages have their own
/// room (or share the hot frames', [`Fabric::SHARED_ROOM`]), and once the receiver took
/// its messages there is room again.
pub fn full_inbox_fails_after_the_send_timeout<F: Fabric>(run_id: fn(&str) -> String) {
    full_inbox::<F>(run_id, true);
}

/// [`full_inbox_fails_after_the_send_timeout`], with a receiver that has received before
/// the inbox fills (`polled`) or has only opened (iceoryx2 connects a subscriber to a
/// publisher when it first receives: until then a full buffer drops instead of pushing
/// back, which the backend must make up for).
pub fn full_inbox<F: Fabric>(run_id: fn(&str) -> String, polled: bool) {
    let l = SwarmLayout::new(run_id("contract-full"), 1, 128);
    let (f, _g) = F::new(&l, Duration::from_millis(50));
    let mut world = open(&f, Peer::World);
    let mut agent = open(&f, Peer::Agent(0));
    if polled {
        agent.send_hot(Peer::World, &frame(0)).expect("send");
        assert!(world.recv(WAIT).expect("recv").is_some());
    }
    let senders = l.senders_to(Peer::World).len();
    // A shared queue also holds what the backend sends for itself: the iceoryx2
    // backend's connection probe, which waits there until the receiver's first receive.
    let room = super::hot_buffer_size(senders)
        + if F::SHARED_ROOM {
            super::ctrl_buffer_size(senders) - usize::from(!polled)
        } else {
            0
        };
    for i in 0..room {
        if let Err(e) = agent.send_hot(Peer::World, &frame(i as u32)) {
            panic!("send {i} of {room}: {e}");
        }
    }
    let t0 = Instant::now();
    let err = agent
        .send_hot(Peer::World, &frame(999))
        .expect_err("the inbox is full");
    assert!(
        matches!(
            err,
            TransportError::ReceiverFull {
                to: Peer::World,
                ..
            }
        ),
        "{err}"
    );
    assert!(t0.elapsed() >= Duration::from_millis(50));
    if F::SHARED_ROOM {
        let err = agent
            .send_ctrl(Peer::World, b"no room")
            .expect_err("the shared queue is full");
        assert!(matches!(err, TransportError::ReceiverFull { .. }), "{err}");
    } else {
        agent.send_ctrl(Peer::World, b"still room").expect("send");
    }
    let mut got = Vec::new();
    // (a network backend's messages may still be on their way)
    let patience = if F::SYNCHRONOUS {
        Duration::ZERO
    } else {
        Duration::from_millis(300)
    };
    while let Some(r) = world.recv(patience).expect("recv") {
        got.push(r.msg);
    }
    assert_eq!(got.len(), room + usize::from(!F::SHARED_ROOM));
    assert_eq!(
        got[..room],
        (0..room as u32)
            .map(|i| Incoming::Hot(frame(i)))
            .collect::<Vec<_>>()[..]
    );
    if !F::SHARED_ROOM {
        assert_eq!(got.last(), Some(&Incoming::Ctrl(b"still room".to_vec())));
    }
    agent
        .send_hot(Peer::World, &frame(1000))
        .expect("room again");
    assert_eq!(next(&mut world), Incoming::Hot(frame(1000)));
}

/// `wait_connected` says `false` after its timeout while the peer is absent, `true` once
/// it opened.
pub fn wait_connected<F: Fabric>(run_id: fn(&str) -> String) {
    let (f, _g, _l) = swarm::<F>(run_id, "contract-connect", 1, 128);
    let mut agent = open(&f, Peer::Agent(0));
    let t0 = Instant::now();
    assert!(!agent
        .wait_connected(Peer::World, Duration::from_millis(30))
        .expect("wait"));
    assert!(t0.elapsed() >= Duration::from_millis(30));
    let f2 = f.clone();
    let world = std::thread::spawn(move || {
        std::thread::sleep(Duration::from_millis(50));
        let mut w = open(&f2, Peer::World);
        next(&mut w)
    });
    assert!(agent.wait_connected(Peer::World, WAIT).expect("wait"));
    agent.send_hot(Peer::World, &frame(5)).expect("send");
    assert_eq!(world.join().expect("world"), Incoming::Hot(frame(5)));
}

/// Publishing succeeds with nobody watching and is the world's alone; a new observer
/// first gets the newest state; a slow one keeps only the newest few.
pub fn state_broadcast_is_lossy_and_never_blocks<F: Fabric>(run_id: fn(&str) -> String) {
    let (f, _g, _l) = swarm::<F>(run_id, "contract-state", 1, 1024);
    let mut world = open(&f, Peer::World);
    let mut agent = open(&f, Peer::Agent(0));
    world.publish_state(b"s0").expect("nobody watching is fine");
    assert!(matches!(
        agent.publish_state(b"x"),
        Err(TransportError::WrongRole { .. })
    ));
    assert!(matches!(
        world.publish_state(&[0; 1025]),
        Err(TransportError::MessageTooLarge { .. })
    ));
    let mut w1 = f.watch().expect("watch");
    // (the iceoryx2 world hands out the newest state while it polls its inbox)
    assert_eq!(world.try_recv().expect("try_recv"), None);
    assert_eq!(w1.next(WAIT).expect("next"), Some(b"s0".to_vec()));
    for i in 0..20u8 {
        world.publish_state(&[i; 100]).expect("publish");
    }
    let mut seen = Vec::new();
    if F::SYNCHRONOUS {
        while let Some(s) = w1.try_next().expect("try_next") {
            seen.push(s[0]);
        }
        assert_eq!(seen, (20 - STATE_BUFFER_SIZE as u8..20).collect::<Vec<_>>());
    } else {
        // The states are on their way: the newest arrives, in order, whatever was lost.
        while seen.last() != Some(&19) {
            let s = w1
                .next(WAIT)
                .expect("next")
                .expect("the newest state arrives");
            seen.push(s[0]);
        }
        assert!(seen.windows(2).all(|w| w[0] < w[1]), "{seen:?}");
    }
    let t0 = Instant::now();
    assert_eq!(w1.next(Duration::from_millis(50)).expect("next"), None);
    assert!(t0.elapsed() >= Duration::from_millis(50));
}

/// With [`Routes::Mesh`] agents reach each other (and still the world and the
/// coordinator), each message with its true sender.
pub fn mesh_routes_let_agents_talk<F: Fabric>(run_id: fn(&str) -> String) {
    let l = SwarmLayout::new(run_id("contract-mesh"), 3, 256).with_routes(Routes::Mesh);
    let (f, _g) = F::new(&l, Duration::from_secs(1));
    let mut a = [
        open(&f, Peer::Agent(0)),
        open(&f, Peer::Agent(1)),
        open(&f, Peer::Agent(2)),
    ];
    a[0].send_ctrl(Peer::Agent(2), b"from 0").expect("send");
    a[1].send_hot(Peer::Agent(2), &frame(1)).expect("send");
    let mut got = Vec::new();
    for _ in 0..2 {
        let r = received(&mut a[2]);
        got.push((r.from, r.msg));
    }
    got.sort_by_key(|(s, _)| *s);
    assert_eq!(
        got,
        vec![
            (Peer::Agent(0), Incoming::Ctrl(b"from 0".to_vec())),
            (Peer::Agent(1), Incoming::Hot(frame(1))),
        ]
    );
    assert!(matches!(
        a[0].send_hot(Peer::Agent(0), &frame(0)),
        Err(TransportError::NotRoutable { .. })
    ));
}
