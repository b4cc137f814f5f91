//! Ping-pong between two processes over the iceoryx2 transport.
//!
//! ```text
//! cargo run --release -p transport-ipc --example ipc_pingpong -- [ROUNDS] [--raw] [--idle SECS] [--agents N]
//!     [--place one-core|spread] [--fanout K] [--events futex|socket]
//! ```
//!
//! `--place one-core` pins both processes to one core (the last of this process's affinity
//! mask), `--place spread` the world to the first core and the agent to the last (a
//! wake-up across cores every message); without it the kernel places them.
//!
//! `--fanout K` plays a fan-out pattern instead (that of the batched rounds the swarm had
//! until issue 22, kept as a transport measurement): K agent processes, and each round the world sends every one of them a frame and then takes their K
//! answers; it reports the time per answer and how often the world was woken per round
//! (1 if it slept through the agents' answers until the last).
//!
//! `--agents N` lays the swarm out for N agents (the world's outboxes, buffer sizes and
//! service limits as in a swarm of N, the child playing agent 0) and waits the way the
//! swarm does (world `recv` 200 ms slices, agent `recv` 250 ms slices): the message
//! pattern of one synchronous turn in the turn-by-turn setting (`--rounds turns`), world ->
//! agent `Look` hot frame, agent -> world one-action `Plan` hot frame, between two processes. `scripts/bench.sh` compares the swarm with it.
//!
//! The parent ("world") re-executes this binary as the child ("agent-0"),
//! sends `ROUNDS` (default 200000) hot frames one at a time and waits for each
//! echo: HotFrame sample + event notification + blocking listener wait, the
//! transport's pattern. By default the real [`IpcTransport`] is used; `--raw`
//! runs the same pattern on bare iceoryx2 ports (no ordering header, no
//! bookkeeping) to show the transport's own overhead; `--events socket` runs it on
//! iceoryx2's own `ipc` service (events through a unix datagram socket) instead of the
//! transport's (events through a futex, `transport_ipc::service`), to show what
//! the event mechanism costs.
//!
//! Afterwards both processes block in `recv` with no traffic for `SECS`
//! (default 5) seconds and report the CPU they used meanwhile.

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use shared::cpus::CpuSet;
use shared::transport::{unique_run_id, HotFrame, Incoming, Peer, SwarmLayout, Transport};
use transport_ipc as tipc;
use transport_ipc::{HotSample, IpcOptions, IpcTransport};

type Error = Box<dyn std::error::Error>;

const TIMEOUT: Duration = Duration::from_secs(10);
/// The swarm's waiting slices: the world-server's `recv` while awaiting an action, and the
/// agent's `recv` between turns (world/src/server/rounds.rs, agent/src/node/clock.rs).
const WORLD_SLICE: Duration = Duration::from_millis(200);
const AGENT_SLICE: Duration = Duration::from_millis(250);

/// `recv` in slices of `slice` until `timeout`, as the swarm's loops do.
fn recv_sliced(
    t: &mut IpcTransport,
    slice: Duration,
    timeout: Duration,
) -> Result<Option<Incoming>, Error> {
    let start = Instant::now();
    loop {
        if let Some(r) = t.recv(slice)? {
            return Ok(Some(r.msg));
        }
        if start.elapsed() >= timeout {
            return Ok(None);
        }
    }
}

/// Where the processes run (`--place`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Place {
    /// Wherever the kernel puts them.
    Free,
    /// All on one core.
    Same,
    /// The world on one core, the agents on another.
    Spread,
}

/// The cores of the world and of the agents under `place` (`None`: not pinned).
fn cores(place: Place) -> Result<(Option<CpuSet>, Option<CpuSet>), Error> {
    let mine = CpuSet::of_this_thread()?;
    Ok(match place {
        Place::Free => (None, None),
        Place::Same => {
            let c = CpuSet::one(mine.last());
            (Some(c.clone()), Some(c))
        }
        Place::Spread => {
            if mine.len() < 2 {
                return Err(
                    format!("--place spread needs two cores; this process may use {mine}").into(),
                );
            }
            (
                Some(CpuSet::one(mine.cores()[0])),
                Some(CpuSet::one(mine.last())),
            )
        }
    })
}

fn main() -> Result<(), Error> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.first().map(String::as_str) == Some("child") {
        let run_id = args.get(1).ok_or("child: missing run id")?.clone();
        let mode = args.get(2).map(String::as_str);
        let agents: u32 = args.get(3).map(|a| a.parse()).transpose()?.unwrap_or(1);
        let me: u32 = args.get(4).map(|a| a.parse()).transpose()?.unwrap_or(0);
        if let Some(list) = args.get(5).filter(|l| *l != "-") {
            CpuSet::parse(list)?.pin_this_process()?;
        }
        let layout = SwarmLayout::new(run_id, agents, 1024);
        return match mode {
            Some("raw-socket") => raw::child::<iceoryx2::prelude::ipc::Service>(&layout),
            Some("raw-futex") => raw::child::<transport_ipc::service::Ipc>(&layout),
            _ => child(&layout, me),
        };
    }
    let mut rounds: u32 = 200_000;
    let mut raw = false;
    let mut idle = Duration::from_secs(5);
    let mut agents: u32 = 1;
    let mut place = Place::Free;
    let mut fanout: Option<u32> = None;
    let mut socket_events = false;
    let mut it = args.iter();
    while let Some(a) = it.next() {
        match a.as_str() {
            "--raw" => raw = true,
            "--events" => {
                socket_events = match it.next().map(String::as_str) {
                    Some("futex") => false,
                    Some("socket") => true,
                    other => return Err(format!("--events futex|socket, not {other:?}").into()),
                }
            }
            "--idle" => {
                let secs: f64 = it.next().ok_or("--idle needs seconds")?.parse()?;
                idle = Duration::from_secs_f64(secs);
            }
            "--agents" => agents = it.next().ok_or("--agents needs a number")?.parse()?,
            "--place" => {
                place = match it.next().map(String::as_str) {
                    Some("one-core") => Place::Same,
                    Some("spread") => Place::Spread,
                    other => return Err(format!("--place one-core|spread, not {other:?}").into()),
                }
            }
            "--fanout" => {
                let k: u32 = it.next().ok_or("--fanout needs a number")?.parse()?;
                if k == 0 {
                    return Err("--fanout needs at least one agent".into());
                }
                fanout = Some(k);
            }
            n => rounds = n.parse()?,
        }
    }
    let (world_cores, agent_cores) = cores(place)?;
    if let Some(c) = &world_cores {
        c.pin_this_process()?;
    }
    let placed = Placed {
        agents: agent_cores,
    };
    let agents = agents.max(fanout.unwrap_or(1));
    let layout = SwarmLayout::new(unique_run_id("pingpong"), agents, 1024);
    println!(
        "placement: {} (world on {}, agents on {})",
        match place {
            Place::Free => "free",
            Place::Same => "one-core",
            Place::Spread => "spread",
        },
        world_cores.map_or("any core".to_string(), |c| format!("core {c}")),
        placed
            .agents
            .as_ref()
            .map_or("any core".to_string(), |c| format!("core {c}"))
    );
    let result = match (raw, fanout) {
        (true, _) if socket_events => {
            raw::parent::<iceoryx2::prelude::ipc::Service>(&layout, rounds, idle, &placed)
        }
        (true, _) => raw::parent::<transport_ipc::service::Ipc>(&layout, rounds, idle, &placed),
        (false, Some(k)) => fanout_parent(&layout, rounds, k, &placed),
        (false, None) => parent(&layout, rounds, idle, &placed),
    };
    // Everything is dropped by now; delete iceoryx2's per-prefix leftovers.
    let removed = tipc::remove_run_resources(&layout)?;
    let left = tipc::run_resources(&layout)?;
    println!(
        "cleanup: removed {removed} leftover path(s), {} remain",
        left.len()
    );
    result
}

/// Where the children go.
struct Placed {
    agents: Option<CpuSet>,
}

fn spawn_child(
    layout: &SwarmLayout,
    mode: &str,
    me: u32,
    placed: &Placed,
) -> Result<std::process::Child, Error> {
    let exe = std::env::current_exe()?;
    let mut cmd = Command::new(exe);
    cmd.arg("child")
        .arg(&layout.run_id)
        .arg(mode)
        .arg(layout.agents.to_string())
        .arg(me.to_string())
        .arg(
            placed
                .agents
                .as_ref()
                .map_or("-".to_string(), |c| c.to_string()),
        );
    Ok(cmd.stdin(Stdio::null()).spawn()?)
}

fn frame(i: u32) -> HotFrame {
    HotFrame {
        kind: 1,
        module: 0,
        episode: 0,
        step: i,
        a: u64::from(i) * 3,
        b: 0,
    }
}

fn report(mode: &str, rounds: u32, elapsed: Duration) {
    let rate = f64::from(rounds) / elapsed.as_secs_f64();
    println!(
        "[{mode}] {rounds} round trips in {:.3} s: {:.0} round trips/s, mean RTT {:.2} us",
        elapsed.as_secs_f64(),
        rate,
        elapsed.as_secs_f64() * 1e6 / f64::from(rounds)
    );
}

/// CPU time of this process so far: (utime+stime from /proc/self/stat in
/// seconds, assuming 100 ticks/s; on-CPU ns of the main thread from
/// /proc/self/schedstat; voluntary context switches).
#[derive(Clone, Copy, Debug)]
struct Cpu {
    ticks_s: f64,
    sched_ns: u64,
    voluntary_switches: u64,
}

fn cpu_now() -> Result<Cpu, Error> {
    let stat = std::fs::read_to_string("/proc/self/stat")?;
    // fields after the ")" that closes the command name; utime/stime are
    // fields 14 and 15 of the full line, i.e. 12 and 13 after it
    let rest = stat.rsplit_once(')').ok_or("bad /proc/self/stat")?.1;
    let f: Vec<&str> = rest.split_whitespace().collect();
    let utime: u64 = f.get(11).ok_or("bad stat")?.parse()?;
    let stime: u64 = f.get(12).ok_or("bad stat")?.parse()?;
    let sched = std::fs::read_to_string("/proc/self/schedstat")?;
    let sched_ns: u64 = sched
        .split_whitespace()
        .next()
        .ok_or("bad schedstat")?
        .parse()?;
    let status = std::fs::read_to_string("/proc/self/status")?;
    let voluntary_switches = status
        .lines()
        .find_map(|l| l.strip_prefix("voluntary_ctxt_switches:"))
        .and_then(|v| v.trim().parse().ok())
        .unwrap_or(0);
    Ok(Cpu {
        ticks_s: (utime + stime) as f64 / 100.0,
        sched_ns,
        voluntary_switches,
    })
}

fn idle_line(who: &str, before: Cpu, after: Cpu, wall: Duration) -> String {
    let cpu = (after.sched_ns - before.sched_ns) as f64 / 1e9;
    format!(
        "[{who}] blocked {:.2} s: cpu {:.6} s ({:.4}% of a core; utime+stime {:.2} s), {} wakeups",
        wall.as_secs_f64(),
        cpu,
        100.0 * cpu / wall.as_secs_f64(),
        after.ticks_s - before.ticks_s,
        after.voluntary_switches - before.voluntary_switches,
    )
}

// ---------------------------------------------------------------------------
// through the transport
// ---------------------------------------------------------------------------

fn parent(layout: &SwarmLayout, rounds: u32, idle: Duration, placed: &Placed) -> Result<(), Error> {
    let mut world: IpcTransport = IpcTransport::open(layout, Peer::World, &IpcOptions::default())?;
    let mut child = spawn_child(layout, "transport", 0, placed)?;
    match world.recv(Duration::from_secs(30))?.map(|r| r.msg) {
        Some(Incoming::Ctrl(b)) if b == b"ready" => {}
        other => return Err(format!("child did not come up: {other:?}").into()),
    }
    let ping = |world: &mut IpcTransport, i: u32| -> Result<(), Error> {
        world.send_hot(Peer::Agent(0), &frame(i))?;
        match recv_sliced(world, WORLD_SLICE, TIMEOUT)? {
            Some(Incoming::Hot(f)) if f.step == i => Ok(()),
            other => Err(format!("round {i}: unexpected {other:?}").into()),
        }
    };
    for i in 0..2000 {
        ping(&mut world, i)?;
    }
    let t0 = Instant::now();
    for i in 0..rounds {
        ping(&mut world, i)?;
    }
    report("transport", rounds, t0.elapsed());

    // idle: the child blocks in recv for `idle`, then reports; meanwhile we
    // block in recv waiting for that report
    world.send_ctrl(
        Peer::Agent(0),
        format!("idle {}", idle.as_secs_f64()).as_bytes(),
    )?;
    let before = cpu_now()?;
    let t0 = Instant::now();
    let msg = world.recv(idle + TIMEOUT)?.map(|r| r.msg);
    let wall = t0.elapsed();
    let after = cpu_now()?;
    match msg {
        Some(Incoming::Ctrl(b)) => println!("{}", String::from_utf8_lossy(&b)),
        other => return Err(format!("no idle report: {other:?}").into()),
    }
    println!("{}", idle_line("world waiting for it", before, after, wall));

    world.send_ctrl(Peer::Agent(0), b"quit")?;
    let status = child.wait()?;
    if !status.success() {
        return Err(format!("child failed: {status}").into());
    }
    Ok(())
}

/// The fan-out pattern (the batched rounds' until issue 22): every round the world sends each of the `k` agents a
/// frame, then takes their `k` answers (in whatever order they come).
fn fanout_parent(layout: &SwarmLayout, rounds: u32, k: u32, placed: &Placed) -> Result<(), Error> {
    let mut world: IpcTransport = IpcTransport::open(layout, Peer::World, &IpcOptions::default())?;
    let mut children = Vec::new();
    for i in 0..k {
        children.push(spawn_child(layout, "transport", i, placed)?);
    }
    for _ in 0..k {
        match world.recv(Duration::from_secs(30))?.map(|r| r.msg) {
            Some(Incoming::Ctrl(b)) if b == b"ready" => {}
            other => return Err(format!("a child did not come up: {other:?}").into()),
        }
    }
    let round = |world: &mut IpcTransport, r: u32| -> Result<(), Error> {
        for i in 0..k {
            world.send_hot(Peer::Agent(i), &frame(r))?;
        }
        for _ in 0..k {
            match recv_sliced(world, WORLD_SLICE, TIMEOUT)? {
                Some(Incoming::Hot(f)) if f.step == r => {}
                other => return Err(format!("round {r}: unexpected {other:?}").into()),
            }
        }
        Ok(())
    };
    for r in 0..(2000 / k).max(10) {
        round(&mut world, r)?;
    }
    let before = cpu_now()?;
    let t0 = Instant::now();
    for r in 0..rounds {
        round(&mut world, r)?;
    }
    let elapsed = t0.elapsed();
    let after = cpu_now()?;
    let answers = f64::from(rounds) * f64::from(k);
    println!(
        "[fanout {k}] {rounds} rounds in {:.3} s: {:.0} answers/s, {:.2} us per answer, {:.2} world wake-ups per round",
        elapsed.as_secs_f64(),
        answers / elapsed.as_secs_f64(),
        elapsed.as_secs_f64() * 1e6 / answers,
        (after.voluntary_switches - before.voluntary_switches) as f64 / f64::from(rounds),
    );
    for i in 0..k {
        world.send_ctrl(Peer::Agent(i), b"quit")?;
    }
    for mut c in children {
        let status = c.wait()?;
        if !status.success() {
            return Err(format!("child failed: {status}").into());
        }
    }
    Ok(())
}

fn child(layout: &SwarmLayout, me: u32) -> Result<(), Error> {
    let mut agent: IpcTransport =
        IpcTransport::open(layout, Peer::Agent(me), &IpcOptions::default())?;
    agent.send_ctrl(Peer::World, b"ready")?;
    loop {
        match recv_sliced(&mut agent, AGENT_SLICE, TIMEOUT)? {
            Some(Incoming::Hot(f)) => agent.send_hot(Peer::World, &f)?,
            Some(Incoming::Ctrl(b)) if b == b"quit" => return Ok(()),
            Some(Incoming::Ctrl(b)) => {
                let text = String::from_utf8_lossy(&b).to_string();
                let secs: f64 = text
                    .strip_prefix("idle ")
                    .ok_or("unknown command")?
                    .parse()?;
                let before = cpu_now()?;
                let t0 = Instant::now();
                let got = agent.recv(Duration::from_secs_f64(secs))?;
                let wall = t0.elapsed();
                let after = cpu_now()?;
                if got.is_some() {
                    return Err("traffic during idle".into());
                }
                let line = idle_line("agent in recv", before, after, wall);
                agent.send_ctrl(Peer::World, line.as_bytes())?;
            }
            None => return Err("parent went silent".into()),
        }
    }
}

// ---------------------------------------------------------------------------
// the same pattern on bare iceoryx2 ports
// ---------------------------------------------------------------------------

mod raw {
    use super::*;
    use iceoryx2::port::listener::Listener;
    use iceoryx2::port::notifier::Notifier;
    use iceoryx2::port::publisher::Publisher;
    use iceoryx2::port::subscriber::Subscriber;
    use iceoryx2::prelude::*;

    use iceoryx2::service::Service;

    struct End<S: Service> {
        publisher: Publisher<S, HotSample, ()>,
        subscriber: Subscriber<S, HotSample, ()>,
        notifier: Notifier<S>,
        listener: Listener<S>,
        _node: Node<S>,
    }

    /// The events' kind, for the child's command line and the report.
    fn mode<S: Service>() -> &'static str {
        if std::any::type_name::<S>().starts_with("transport_ipc::") {
            "raw-futex"
        } else {
            "raw-socket"
        }
    }

    fn open<S: Service>(layout: &SwarmLayout, me: &str, other: &str) -> Result<End<S>, Error> {
        // same namespace and root directory as the transport
        let config = tipc::run_config(layout, &IpcOptions::default())?;
        let node = NodeBuilder::new()
            .name(&NodeName::new(me)?)
            .config(&config)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<S>()?;
        let pubsub = |to: &str| {
            node.service_builder(&ServiceName::new(&format!("raw/{to}/hot")).expect("valid name"))
                .publish_subscribe::<HotSample>()
                .enable_safe_overflow(false)
                .history_size(0)
                .subscriber_max_buffer_size(4)
                .max_publishers(2)
                .max_subscribers(2)
                .max_nodes(4)
                .open_or_create()
        };
        let event = |to: &str| {
            node.service_builder(&ServiceName::new(&format!("raw/{to}/wake")).expect("valid name"))
                .event()
                .event_id_max_value(7)
                .max_notifiers(2)
                .max_listeners(2)
                .max_nodes(4)
                .open_or_create()
        };
        let inbox = pubsub(me)?;
        let wake = event(me)?;
        let outbox = pubsub(other)?;
        let other_wake = event(other)?;
        Ok(End {
            listener: wake.listener_builder().create()?,
            subscriber: inbox.subscriber_builder().create()?,
            publisher: outbox.publisher_builder().create()?,
            notifier: other_wake.notifier_builder().create()?,
            _node: node,
        })
    }

    impl<S: Service> End<S> {
        fn send(&self, f: HotFrame) -> Result<(), Error> {
            if self.publisher.send_copy(HotSample(f))? == 0 {
                return Err("no receiver".into());
            }
            self.notifier.notify()?;
            Ok(())
        }

        fn recv(&self, timeout: Duration) -> Result<Option<HotFrame>, Error> {
            let start = Instant::now();
            loop {
                self.listener.try_wait(|_| {})?;
                if let Some(s) = self.subscriber.receive()? {
                    return Ok(Some(s.payload().0));
                }
                let remaining = timeout.saturating_sub(start.elapsed());
                if remaining.is_zero() {
                    return Ok(None);
                }
                self.listener.timed_wait(|_| {}, remaining)?;
            }
        }
    }

    pub fn parent<S: Service>(
        layout: &SwarmLayout,
        rounds: u32,
        idle: Duration,
        placed: &Placed,
    ) -> Result<(), Error> {
        let end = open::<S>(layout, "world", "agent-0")?;
        let mut child = spawn_child(layout, mode::<S>(), 0, placed)?;
        // the child says hello with step u32::MAX
        match end.recv(Duration::from_secs(30))? {
            Some(f) if f.step == u32::MAX => {}
            other => return Err(format!("child did not come up: {other:?}").into()),
        }
        let ping = |i: u32| -> Result<(), Error> {
            end.send(frame(i))?;
            match end.recv(TIMEOUT)? {
                Some(f) if f.step == i => Ok(()),
                other => Err(format!("round {i}: unexpected {other:?}").into()),
            }
        };
        for i in 0..2000 {
            ping(i)?;
        }
        let t0 = Instant::now();
        for i in 0..rounds {
            ping(i)?;
        }
        let what = if mode::<S>() == "raw-futex" {
            "raw iceoryx2, futex events"
        } else {
            "raw iceoryx2, socket events"
        };
        report(what, rounds, t0.elapsed());
        let before = cpu_now()?;
        let t0 = Instant::now();
        let got = end.recv(idle)?;
        let wall = t0.elapsed();
        let after = cpu_now()?;
        if got.is_some() {
            return Err("traffic during idle".into());
        }
        println!("{}", idle_line("raw world in recv", before, after, wall));
        // quit: kind 0
        end.send(HotFrame::default())?;
        let status = child.wait()?;
        if !status.success() {
            return Err(format!("child failed: {status}").into());
        }
        Ok(())
    }

    pub fn child<S: Service>(layout: &SwarmLayout) -> Result<(), Error> {
        let end = open::<S>(layout, "agent-0", "world")?;
        let hello = HotFrame {
            step: u32::MAX,
            ..HotFrame::default()
        };
        let t0 = Instant::now();
        // the parent's subscriber exists already, but be patient anyway
        while end.send(hello).is_err() {
            if t0.elapsed() > TIMEOUT {
                return Err("parent not reachable".into());
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        loop {
            match end.recv(TIMEOUT + Duration::from_secs(60))? {
                Some(f) if f.kind == 0 => return Ok(()),
                Some(f) => end.send(f)?,
                None => return Err("parent went silent".into()),
            }
        }
    }
}
