//! The protocol in one process: the real driver, world-server and agent loops as threads
//! on the in-memory transport (`integration_tests::threads`), faults from the tests'
//! faulty peers (`integration_tests::fault`). Each run here is what `coordinator swarm`
//! does over iceoryx2 with processes, minus the processes: in synchronous mode it must
//! write the engine's `curve.csv` byte for byte. Fast and deterministic; the tests that
//! need real processes (kill -9, SIGSTOP, the binaries' command lines) are in `swarm.rs`,
//! `stages.rs` and `reliability.rs`.

use clap::Parser;
use coordinator::swarm::{OnAgentFailure, SwarmOptions};
use integration_tests::fault::Fault;
use integration_tests::threads::{any_endpoint_open, swarm_in_threads_with};
use integration_tests::Scratch;
use learning::output::RunDir;
use learning::run_loop::CheckpointOptions;
use shared::config::RunConfig;
use std::path::Path;
use std::time::Duration;
use world::server::RoundProtocol;

#[derive(Parser)]
struct Cli {
    #[command(flatten)]
    run: learning::args::RunArgs,
}

/// The configuration `coordinator train ARGS` would run.
pub(crate) fn config(args: &str) -> RunConfig {
    let argv = std::iter::once("train").chain(args.split_whitespace());
    Cli::parse_from(argv)
        .run
        .to_config()
        .expect("a valid configuration")
}

pub(crate) fn read(dir: &Path, name: &str) -> String {
    std::fs::read_to_string(dir.join(name))
        .unwrap_or_else(|e| panic!("{}: {e}", dir.join(name).display()))
}

pub(crate) fn params(dir: &Path, name: &str) -> Vec<f64> {
    shared::policy_file::PolicyFile::load(&dir.join(name))
        .unwrap_or_else(|e| panic!("{name}: {e}"))
        .params
}

/// `coordinator train` of `cfg` into `dir`, in-process.
pub(crate) fn engine(cfg: &RunConfig, dir: &Path) {
    let rd = RunDir::create(dir).expect("run dir");
    learning::train::train_with(cfg, &rd, &CheckpointOptions::default()).expect("engine run");
}

/// The options of a run without faults: the default agent timeout (2 s), far beyond any
/// wait of a loaded machine, so no agent is ever taken for hung.
pub(crate) fn options() -> SwarmOptions {
    SwarmOptions {
        step_timeout: Duration::from_secs(20),
        start_timeout: Duration::from_secs(20),
        ..SwarmOptions::default()
    }
}

/// The options of a run with a hung agent: found after 500 ms of silence.
fn impatient() -> SwarmOptions {
    SwarmOptions {
        agent_timeout: Duration::from_millis(500),
        ..options()
    }
}

/// The swarm on threads of `cfg` into `dir` with `opts` and `faults`; checks that no
/// node is left when it returns.
pub(crate) fn threads(
    cfg: &RunConfig,
    dir: &Path,
    opts: &SwarmOptions,
    faults: &[(u32, Fault)],
) -> anyhow::Result<()> {
    let (_, hub) = swarm_in_threads_with(cfg, dir, opts, faults, |_| {})?;
    assert!(!any_endpoint_open(&hub), "a node was left running");
    Ok(())
}

/// The swarm on threads writes the engine's curve and learns the engine's parameters.
pub(crate) fn equals_the_engine(args: &str, policies: &[&str]) {
    let s = Scratch::new("proto-eq");
    let cfg = config(args);
    engine(&cfg, &s.join("engine"));
    threads(&cfg, &s.join("swarm"), &options(), &[]).expect("swarm on threads");
    assert_eq!(
        read(&s.join("swarm"), "curve.csv"),
        read(&s.join("engine"), "curve.csv"),
        "{args}"
    );
    for p in policies {
        assert_eq!(
            params(&s.join("swarm"), p),
            params(&s.join("engine"), p),
            "{args}: {p}"
        );
    }
}

#[test]
fn pooled_gaps_on_threads_equals_the_engine() {
    equals_the_engine(
        "--modules 6 --episodes 60 --steps 30 --seed 3",
        &["policy.bin"],
    );
}

/// The reward baseline (issue 24's remedy) is the coordinator's: the agents learn from
/// the advantage it sends, the engine's arithmetic, pooled and independent.
#[test]
fn a_reward_baseline_on_threads_equals_the_engine() {
    equals_the_engine(
        "--modules 6 --episodes 60 --steps 30 --seed 3 --reward-baseline 0.05",
        &["policy.bin"],
    );
    equals_the_engine(
        "--modules 4 --episodes 40 --steps 20 --seed 9 --learning independent --reward-baseline 0.1",
        &["policy.bin", "policies/module-2.bin"],
    );
}

#[test]
fn independent_learners_on_threads_equal_the_engine() {
    equals_the_engine(
        "--modules 4 --episodes 40 --steps 20 --seed 9 --learning independent",
        &[
            "policy.bin",
            "policies/module-0.bin",
            "policies/module-3.bin",
        ],
    );
}

#[test]
fn llgaps_on_threads_equals_the_engine() {
    equals_the_engine(
        "--modules 5 --episodes 30 --steps 20 --seed 4 --algorithm llgaps --features moore2-144",
        &["policy.bin"],
    );
    equals_the_engine(
        "--modules 4 --episodes 20 --steps 15 --seed 5 --algorithm llgaps --observation vonneumann --actions async11 --features vonneumann-220",
        &["policy.bin"],
    );
}

#[test]
fn the_handcoded_policy_on_threads_equals_the_engine() {
    equals_the_engine(
        "--modules 6 --episodes 5 --seed 2 --algorithm handcoded",
        &["policy.bin"],
    );
}

/// IGAPS: agents join between stages and take the carried-over tables; curve and stages
/// as the engine's (a lattice with obstacles too).
#[test]
fn igaps_stages_on_threads_equal_the_engine() {
    for args in [
        "--algorithm igaps --modules 6 --episodes 90 --steps 20 --seed 3",
        "--algorithm igaps --modules 6 --episodes 90 --steps 20 --seed 8 --learning independent",
        // The reward baseline's running mean starts again at each stage, in both.
        "--algorithm igaps --modules 6 --episodes 90 --steps 20 --seed 5 --reward-baseline 0.05",
    ] {
        let s = Scratch::new("proto-igaps");
        let cfg = config(args);
        engine(&cfg, &s.join("engine"));
        threads(&cfg, &s.join("swarm"), &options(), &[]).expect("swarm on threads");
        for f in ["curve.csv", "stages.csv"] {
            assert_eq!(
                read(&s.join("swarm"), f),
                read(&s.join("engine"), f),
                "{args}: {f}"
            );
        }
        let stages = read(&s.join("swarm"), "stages.csv");
        assert_eq!(stages.lines().count(), 4, "three stages: {stages}");
    }
}

#[test]
fn igaps_on_a_terrain_on_threads_equals_the_engine() {
    let s = Scratch::new("proto-terrain");
    let lattice = s.join("steps.txt");
    std::fs::write(&lattice, "......\n###...\n###..X\nXXXXXX\n").expect("write");
    let cfg = config(&format!(
        "--algorithm igaps --lattice {} --episodes 60 --steps 20 --seed 2",
        lattice.display()
    ));
    engine(&cfg, &s.join("engine"));
    threads(&cfg, &s.join("swarm"), &options(), &[]).expect("swarm on threads");
    assert_eq!(
        read(&s.join("swarm"), "curve.csv"),
        read(&s.join("engine"), "curve.csv")
    );
}

/// An asynchronous run on threads completes; the driver itself fails a run whose
/// accounting is off (requests answered != n x T, moves applied != moves the agents were
/// told of).
#[test]
fn an_asynchronous_run_on_threads_completes_with_exact_accounting() {
    let s = Scratch::new("proto-async");
    let cfg = config("--execution async --modules 5 --episodes 30 --steps 20 --seed 3");
    threads(&cfg, &s.join("swarm"), &options(), &[]).expect("asynchronous swarm");
    let curve = read(&s.join("swarm"), "curve.csv");
    assert_eq!(curve.lines().count(), 31);
    assert!(
        curve.lines().skip(1).all(|l| l.ends_with(',')),
        "no event: {curve}"
    );
}

/// Stopped after K episodes (`--stop-after`) and resumed, the run is the uninterrupted
/// engine's; IGAPS too, at a stage's end and mid-stage.
#[test]
fn a_run_on_threads_stopped_and_resumed_equals_the_engine() {
    for (args, stops) in [
        ("--modules 4 --episodes 50 --steps 20 --seed 6", vec![10, 33]),
        (
            "--algorithm igaps --modules 6 --episodes 90 --steps 20 --seed 3 --learning independent",
            vec![30, 45],
        ),
    ] {
        let s = Scratch::new("proto-resume");
        let cfg = config(args);
        engine(&cfg, &s.join("engine"));
        let want = read(&s.join("engine"), "curve.csv");
        for at in stops {
            let dir = s.join(&format!("cut-{at}"));
            let mut opts = options();
            opts.checkpoints = CheckpointOptions {
                every: 7,
                resume: false,
                stop_after: Some(at),
                ..CheckpointOptions::default()
            };
            threads(&cfg, &dir, &opts, &[]).expect("first part");
            assert_eq!(read(&dir, "curve.csv").lines().count() as u32, at + 1);
            opts.checkpoints.resume = true;
            // Resumed with the same `--stop-after`, the run stops at once.
            threads(&cfg, &dir, &opts, &[]).expect("resumed, stopped again");
            assert_eq!(read(&dir, "curve.csv").lines().count() as u32, at + 1);
            opts.checkpoints.stop_after = None;
            threads(&cfg, &dir, &opts, &[]).expect("resumed");
            assert_eq!(read(&dir, "curve.csv"), want, "{args}: stopped at {at}");
        }
    }
}

/// Ctrl-C (the nodes' interrupt, raised once the run wrote its first checkpoint) stops
/// the run after the episode under way with a checkpoint; resumed, it is the
/// uninterrupted run.
#[test]
fn an_interrupted_run_on_threads_checkpoints_and_resumes_exactly() {
    let s = Scratch::new("proto-interrupt");
    let cfg = config("--modules 4 --episodes 300 --steps 20 --seed 2");
    engine(&cfg, &s.join("engine"));
    let dir = s.join("swarm");
    let mut opts = options();
    opts.checkpoints.every = 5;
    let first = dir.join("checkpoint.bin");
    let err = swarm_in_threads_with(&cfg, &dir, &opts, &[], |nodes| {
        let flag = nodes.interrupt.clone();
        std::thread::spawn(move || {
            while !first.exists() {
                std::thread::sleep(Duration::from_millis(1));
            }
            flag.store(true, std::sync::atomic::Ordering::SeqCst);
        });
    })
    .err()
    .expect("an interrupted run fails");
    assert!(format!("{err:#}").contains("interrupted after"), "{err:#}");
    let ck = learning::checkpoint::Checkpoint::load(&dir.join("checkpoint.bin"))
        .expect("a checkpoint at the interrupt");
    assert!((5..300).contains(&ck.episodes_done), "{}", ck.episodes_done);
    assert_eq!(
        read(&dir, "curve.csv").lines().count() as u32,
        ck.episodes_done + 1,
        "the curve stops where the checkpoint does"
    );
    opts.checkpoints.resume = true;
    threads(&cfg, &dir, &opts, &[]).expect("resumed");
    assert_eq!(
        read(&dir, "curve.csv"),
        read(&s.join("engine"), "curve.csv")
    );
}

pub(crate) const FAULTY: &str = "--modules 4 --episodes 20 --steps 20 --seed 9";

/// The faults of [`refused_faults_leave_the_curve_of_the_engine`]: (module, fault).
pub(crate) const REFUSED_FAULTS: [(u32, Fault); 6] = [
    (0, Fault::Garbage),
    (3, Fault::ClaimId(1)),
    (0, Fault::ClaimIdLate(3)),
    (1, Fault::ForgeCtrl(2)),
    (0, Fault::ForgeCounts(2)),
    (1, Fault::Flood(60)),
];

/// Faults the swarm refuses leave the curve untouched: undecodable messages, actions in
/// another module's name (before its turn, and queued for it in the same round),
/// orders to the world in the coordinator's name, counters in another module's name,
/// floods of stale and forged frames.
#[test]
fn refused_faults_leave_the_curve_of_the_engine() {
    let s = Scratch::new("proto-refused");
    let cfg = config(FAULTY);
    engine(&cfg, &s.join("engine"));
    let want = read(&s.join("engine"), "curve.csv");
    let mut opts = options();
    opts.on_agent_failure = OnAgentFailure::Abort;
    for (i, fault) in REFUSED_FAULTS {
        let dir = s.join(&format!("{fault:?}"));
        threads(&cfg, &dir, &opts, &[(i, fault)]).unwrap_or_else(|e| panic!("{fault:?}: {e:#}"));
        assert_eq!(
            read(&dir, "curve.csv"),
            want,
            "{fault:?}: the curve is untouched"
        );
    }
}

/// A faulty run's curve, and its episodes that carry an event.
pub(crate) fn faulty(
    args: &str,
    policy: OnAgentFailure,
    fault: (u32, Fault),
) -> (String, Vec<String>) {
    faulty_with(args, policy, fault, RoundProtocol::Turns)
}

/// [`faulty`] with synchronous rounds played as `rounds` says.
pub(crate) fn faulty_with(
    args: &str,
    policy: OnAgentFailure,
    fault: (u32, Fault),
    rounds: RoundProtocol,
) -> (String, Vec<String>) {
    let s = Scratch::new("proto-fault");
    let mut opts = if matches!(fault.1, Fault::HangAt(_)) {
        impatient()
    } else {
        options()
    };
    opts.on_agent_failure = policy;
    opts.rounds = rounds;
    let dir = s.join("out");
    threads(&config(args), &dir, &opts, &[fault]).unwrap_or_else(|e| panic!("{fault:?}: {e:#}"));
    let curve = read(&dir, "curve.csv");
    let marked = curve
        .lines()
        .skip(1)
        .filter(|l| !l.ends_with(','))
        .map(str::to_string)
        .collect();
    (curve, marked)
}

#[test]
fn a_crashing_agent_on_threads_is_restarted_or_left_inert() {
    for (args, at) in [
        (FAULTY, 12),
        (&format!("{FAULTY} --execution async")[..], 12),
    ] {
        let (curve, marked) = faulty(args, OnAgentFailure::Restart, (1, Fault::CrashAt(at)));
        assert_eq!(curve.lines().count(), 21);
        assert_eq!(marked.len(), 1, "{args}: {curve}");
        assert!(marked[0].starts_with(&format!("{at},")), "{marked:?}");
        assert!(
            marked[0].ends_with(",agent-1-died;agent-1-restarted"),
            "{marked:?}"
        );
        let (curve, marked) = faulty(args, OnAgentFailure::Inert, (1, Fault::CrashAt(at)));
        assert_eq!(marked.len(), 1, "{args}: {curve}");
        assert!(marked[0].ends_with(",agent-1-died;inert"), "{marked:?}");
        // The robot keeps its 4 modules; the inert one counts in the reward.
        assert!(curve
            .lines()
            .skip(1)
            .all(|l| l.split(',').nth(1) == Some("4")));
    }
}

/// An agent whose endpoint disappears while the coordinator's watch does not know yet
/// (a remote agent's link dropped: the world's transport sees it first) is failed at
/// the world's word (`AgentGone`), restarted or left inert, and the run goes on. The
/// world used to make the module inert unannounced, and the coordinator stopped the run
/// on an episode with fewer action requests than it expected.
#[test]
fn an_agent_whose_endpoint_vanishes_is_failed_at_the_worlds_word() {
    for args in [FAULTY, &format!("{FAULTY} --execution async")[..]] {
        let (curve, marked) = faulty(args, OnAgentFailure::Restart, (1, Fault::VanishAt(7)));
        assert_eq!(curve.lines().count(), 21, "{args}: every episode ran");
        assert_eq!(marked.len(), 1, "{args}: {curve}");
        assert!(marked[0].starts_with("7,"), "{marked:?}");
        assert!(
            marked[0].ends_with(",agent-1-died;agent-1-restarted"),
            "{marked:?}"
        );
        let (curve, marked) = faulty(args, OnAgentFailure::Inert, (1, Fault::VanishAt(7)));
        assert_eq!(curve.lines().count(), 21, "{args}: every episode ran");
        assert_eq!(marked.len(), 1, "{args}: {curve}");
        assert!(marked[0].ends_with(",agent-1-died;inert"), "{marked:?}");
    }
}

#[test]
fn a_hung_agent_on_threads_is_taken_for_dead_after_the_timeout() {
    for args in [FAULTY, &format!("{FAULTY} --execution async")[..]] {
        let (curve, marked) = faulty(args, OnAgentFailure::Inert, (2, Fault::HangAt(5)));
        assert_eq!(marked.len(), 1, "{args}: {curve}");
        assert!(marked[0].starts_with("5,"), "{marked:?}");
        assert!(marked[0].ends_with(",agent-2-died;inert"), "{marked:?}");
    }
}

#[test]
fn an_agent_failure_with_abort_stops_the_run_on_threads() {
    for args in [FAULTY, &format!("{FAULTY} --execution async")[..]] {
        let s = Scratch::new("proto-abort");
        let mut opts = options();
        opts.on_agent_failure = OnAgentFailure::Abort;
        let err = swarm_in_threads_with(
            &config(args),
            &s.join("out"),
            &opts,
            &[(1, Fault::CrashAt(3))],
            |_| {},
        )
        .err()
        .expect("abort fails the run");
        assert!(
            format!("{err:#}").contains("--on-agent-failure abort"),
            "{err:#}"
        );
        // The curve so far is kept.
        assert_eq!(
            read(&s.join("out"), "curve.csv").lines().count(),
            4,
            "{args}"
        );
    }
}

#[test]
fn an_agent_of_another_protocol_version_is_refused_on_threads() {
    let s = Scratch::new("proto-version");
    let err = swarm_in_threads_with(
        &config(FAULTY),
        &s.join("out"),
        &options(),
        &[(2, Fault::OldProtocol)],
        |_| {},
    )
    .err()
    .expect("refused");
    let text = format!("{err:#}");
    assert!(
        text.contains("speaks another protocol") && text.contains("version 1"),
        "{text}"
    );
}

/// The world-server alone, with the test as its coordinator and its agents (fake peers):
/// an agent whose endpoint is gone (it left, as agents do at a shutdown that reaches
/// them before the world) makes its module inert, and the world plays the episode on
/// with the others instead of failing. Synchronous and asynchronous.
#[test]
fn the_world_goes_on_when_an_agent_left() {
    use shared::messages::agent_to_world::{AgentToWorld, Plan};
    use shared::messages::coordinator_to_world::CoordinatorToWorld;
    use shared::messages::world_to_agent::WorldToAgent;
    use shared::messages::world_to_coordinator::WorldToCoordinator;
    use shared::messages::{decode, encode, Direction};
    use shared::transport::{Incoming, MemoryHub, Peer, Transport};
    use world::server::{World, WorldOptions};

    for execution in ["sync", "async"] {
        let cfg = config(&format!(
            "--modules 3 --episodes 1 --steps 4 --seed 1 --execution {execution}"
        ));
        let layout = shared::messages::layout_for(&integration_tests::unique("left"), 3, &cfg);
        let hub = MemoryHub::new(&layout).expect("hub");
        let mut coord = hub.endpoint(Peer::Coordinator).expect("coordinator");
        let world = World::new(
            hub.endpoint(Peer::World).expect("world"),
            cfg.clone(),
            WorldOptions {
                rounds: world::server::RoundProtocol::Turns,
                ..WorldOptions::default()
            },
        )
        .expect("world");
        let server = std::thread::spawn(move || world.serve());
        let mut agents: Vec<_> = (0..3)
            .map(|i| hub.endpoint(Peer::Agent(i)).expect("agent"))
            .collect();
        // Agent 1 leaves before the episode.
        let gone = agents.remove(1);
        drop(gone);
        let to_world = |c: &mut shared::transport::MemoryTransport, m: &CoordinatorToWorld| {
            c.send_ctrl(Peer::World, &encode(Direction::CoordinatorToWorld, m))
                .expect("to the world")
        };
        to_world(
            &mut coord,
            &CoordinatorToWorld::RunEpisode {
                episode: 0,
                modules: 3,
                beta: 0.5,
            },
        );
        let deadline = std::time::Instant::now() + Duration::from_secs(10);
        let done = 'episode: loop {
            assert!(
                std::time::Instant::now() < deadline,
                "{execution}: no EpisodeDone"
            );
            for a in agents.iter_mut() {
                let Some(Incoming::Hot(f)) = a.try_recv().expect("recv").map(|r| r.msg) else {
                    continue;
                };
                let reply = match WorldToAgent::decode(&f).expect("a frame") {
                    // the rounds in turns: a look's horizon is one round
                    WorldToAgent::Look {
                        module,
                        episode,
                        step,
                        horizon: 1,
                        ..
                    } => AgentToWorld::Plan {
                        module,
                        episode,
                        step,
                        plan: Plan::new(&[8]).expect("a plan"),
                    },
                    WorldToAgent::Start {
                        module, episode, ..
                    } => AgentToWorld::Observe {
                        module,
                        episode,
                        seq: 0,
                    },
                    WorldToAgent::Observation {
                        module,
                        episode,
                        seq,
                        ..
                    } => AgentToWorld::ActAsync {
                        module,
                        episode,
                        seq,
                        action: 8,
                    },
                    WorldToAgent::ActResult {
                        module,
                        episode,
                        seq,
                        ..
                    } if seq + 1 < cfg.steps => AgentToWorld::Observe {
                        module,
                        episode,
                        seq: seq + 1,
                    },
                    WorldToAgent::ActResult { .. }
                    | WorldToAgent::Contact { .. }
                    | WorldToAgent::Look { .. } => continue,
                };
                a.send_hot(Peer::World, &reply.encode())
                    .expect("to the world");
            }
            while let Some(r) = coord.try_recv().expect("recv") {
                let Incoming::Ctrl(b) = r.msg else { continue };
                if let Ok(WorldToCoordinator::EpisodeDone(d)) =
                    decode(Direction::WorldToCoordinator, &b)
                {
                    break 'episode d;
                }
            }
            std::thread::sleep(Duration::from_millis(1));
        };
        assert_eq!(
            done.requests,
            2 * 4,
            "{execution}: the two agents left took their turns"
        );
        to_world(&mut coord, &CoordinatorToWorld::Shutdown);
        server
            .join()
            .expect("the world's thread")
            .expect("the world ends cleanly");
    }
}
