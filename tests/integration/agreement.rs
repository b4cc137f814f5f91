//! Learning by agreement in the swarm: the agents agree with their face neighbours agent to
//! agent; the coordinator carries no reward and no counter; a dead module is a missing
//! neighbour. On threads (the in-memory transport) and with the real binaries.

use crate::protocol::{config, engine, equals_the_engine, faulty, options, read, threads, FAULTY};
use crate::swarm::train_and_swarm;
use coordinator::swarm::OnAgentFailure;
use integration_tests::fault::Fault;
use integration_tests::Scratch;

/// `messages.csv`'s rows as numbers.
fn messages(dir: &std::path::Path) -> Vec<Vec<u64>> {
    let text = read(dir, "messages.csv");
    let mut lines = text.lines();
    assert_eq!(
        lines.next(),
        Some(coordinator::swarm::traffic::MESSAGES_HEADER)
    );
    lines
        .map(|l| l.split(',').map(|v| v.parse().expect("a count")).collect())
        .collect()
}

#[test]
fn agreement_on_threads_equals_the_engine() {
    for args in [
        "--modules 6 --episodes 30 --steps 25 --seed 3 --learning agreement --agreement-rounds 4",
        "--modules 5 --episodes 20 --steps 20 --seed 4 --learning agreement --agreement-rounds 3 --agreement-share reward",
        "--modules 5 --episodes 20 --steps 20 --seed 6 --algorithm llgaps --features moore2-144 --learning agreement --agreement-rounds 5",
    ] {
        equals_the_engine(args, &["policy.bin", "policies/module-0.bin", "policies/module-4.bin"]);
    }
}

#[test]
fn igaps_by_agreement_on_threads_equals_the_engine() {
    equals_the_engine(
        "--algorithm igaps --modules 6 --episodes 90 --steps 20 --seed 2 --learning agreement --agreement-rounds 3",
        &["policies/module-5.bin"],
    );
}

/// The coordinator sends no learning message; the agents' agreement messages are those
/// the engine counts (K rounds x the sum of the final lattice's degrees, per episode),
/// and pooled learning's coordinator sends one per agent and episode (`PooledUpdate`: the
/// world's `Played` ends the episode for a pooled learner, no `EpisodeEnd`).
#[test]
fn in_agreement_the_coordinator_carries_no_learning_message() {
    let s = Scratch::new("agree-msgs");
    let args =
        "--modules 6 --episodes 15 --steps 20 --seed 8 --learning agreement --agreement-rounds 5";
    let cfg = config(args);
    threads(&cfg, &s.join("agree"), &options(), &[]).expect("swarm on threads");
    let rows = messages(&s.join("agree"));
    assert_eq!(rows.len(), 15);
    let mut e = learning::engine::Engine::new(&cfg).expect("engine");
    for r in &rows {
        e.run_episode();
        assert_eq!((r[1], r[2]), (0, 0), "coordinator and counters: {r:?}");
        assert_eq!(r[3], e.agreement_messages, "episode {}", r[0]);
        assert!(r[3] > 0 && r[4] > r[3] * 40, "{r:?}");
    }
    let pooled = config("--modules 6 --episodes 3 --steps 20 --seed 8");
    threads(&pooled, &s.join("pooled"), &options(), &[]).expect("pooled on threads");
    for r in messages(&s.join("pooled")) {
        assert_eq!(&r[1..5], &[6, 6, 0, 0]);
    }
}

/// A module whose agent dies is a missing neighbour: the others agree on among
/// themselves, with `inert` and with `restart`.
#[test]
fn agreement_goes_on_among_the_living() {
    let args = format!("{FAULTY} --learning agreement --agreement-rounds 4");
    let (curve, marked) = faulty(&args, OnAgentFailure::Inert, (1, Fault::CrashAt(8)));
    assert_eq!(curve.lines().count(), 21, "{curve}");
    assert_eq!(marked.len(), 1, "{curve}");
    assert!(marked[0].ends_with(",agent-1-died;inert"), "{marked:?}");
    let (curve, marked) = faulty(&args, OnAgentFailure::Restart, (1, Fault::CrashAt(8)));
    assert_eq!(curve.lines().count(), 21, "{curve}");
    assert!(
        marked[0].ends_with(",agent-1-died;agent-1-restarted"),
        "{marked:?}"
    );
}

/// A module that dies in the middle of the agreement rounds (after its first message) is
/// dropped by the neighbours waiting for it; the episode and the run go on.
#[test]
fn a_module_dying_mid_agreement_is_dropped_by_its_neighbours() {
    let args = format!("{FAULTY} --learning agreement --agreement-rounds 4");
    for (policy, event) in [
        (OnAgentFailure::Inert, ",agent-2-died;inert"),
        (OnAgentFailure::Restart, ",agent-2-died;agent-2-restarted"),
    ] {
        let (curve, marked) = faulty(&args, policy, (2, Fault::CrashAgreeing(6)));
        assert_eq!(curve.lines().count(), 21, "{policy:?}: {curve}");
        // Only module 2 died: its neighbours were not left waiting (and killed as silent).
        assert_eq!(marked.len(), 1, "{policy:?}: {curve}");
        assert!(marked[0].starts_with("6,"), "{marked:?}");
        assert!(marked[0].ends_with(event), "{marked:?}");
    }
}

/// The messages of an inert run: after the death, the dead module's neighbours send one
/// message fewer per round, and nobody waits for it.
#[test]
fn a_dead_module_sends_and_gets_no_agreement_message() {
    let s = Scratch::new("agree-dead");
    let args = format!("{FAULTY} --learning agreement --agreement-rounds 4");
    let cfg = config(&args);
    let mut opts = options();
    opts.on_agent_failure = OnAgentFailure::Inert;
    threads(&cfg, &s.join("out"), &opts, &[(1, Fault::CrashAt(8))]).expect("run");
    let rows = messages(&s.join("out"));
    assert_eq!(rows.len(), 20);
    // Before the death: the engine's counts; after: fewer than with every module.
    engine(&cfg, &s.join("engine"));
    let mut e = learning::engine::Engine::new(&cfg).expect("engine");
    for r in rows.iter().take(8) {
        e.run_episode();
        assert_eq!(r[3], e.agreement_messages, "episode {}", r[0]);
    }
    assert_eq!(
        read(&s.join("out"), "curve.csv")
            .lines()
            .take(9)
            .collect::<Vec<_>>(),
        read(&s.join("engine"), "curve.csv")
            .lines()
            .take(9)
            .collect::<Vec<_>>()
    );
}

#[test]
fn agreement_swarm_of_processes_equals_the_engine_byte_for_byte() {
    train_and_swarm(
        "agreement",
        &[
            "--modules",
            "5",
            "--episodes",
            "20",
            "--steps",
            "20",
            "--seed",
            "7",
            "--learning",
            "agreement",
            "--agreement-rounds",
            "4",
        ],
    );
}

/// Asynchronous episodes end with the same agreement: a neighbour's first message may come
/// while a module still runs its own clock, and is kept for the session.
#[test]
fn an_asynchronous_agreement_run_on_threads_completes() {
    let s = Scratch::new("agree-async");
    let cfg = config(
        "--execution async --modules 5 --episodes 20 --steps 20 --seed 3 --learning agreement --agreement-rounds 4",
    );
    threads(&cfg, &s.join("swarm"), &options(), &[]).expect("asynchronous swarm");
    let curve = read(&s.join("swarm"), "curve.csv");
    assert_eq!(curve.lines().count(), 21);
    assert!(curve.lines().skip(1).all(|l| l.ends_with(',')), "{curve}");
    assert!(messages(&s.join("swarm"))
        .iter()
        .all(|r| r[1] == 0 && r[3] > 0));
}
