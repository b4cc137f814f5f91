//! Batched synchronous rounds (`--rounds batched`, world/src/server/rounds.rs): every
//! module told what it sees at the round's start, asked again only where its view changed
//! before its turn. The same curve and parameters as the engine (and the turn-by-turn
//! protocol), byte for byte, on threads and with the real processes; the faults the
//! turn-by-turn protocol survives, survived the same way.

use crate::protocol::{config, engine, faulty_with, options, params, read, threads, FAULTY};
use coordinator::swarm::{OnAgentFailure, SwarmOptions};
use integration_tests::fault::Fault;
use integration_tests::{run, unique, Scratch};
use world::server::RoundProtocol;

fn batched() -> SwarmOptions {
    SwarmOptions {
        rounds: RoundProtocol::Batched,
        ..options()
    }
}

/// On threads, batched rounds give the engine's curve and parameters: pooled and
/// independent GAPS, LLGAPS, IGAPS's stages (agents joining between stages), a robot of
/// 20 modules (many rechecks and many proposals that stand).
#[test]
fn batched_rounds_on_threads_equal_the_engine() {
    for (args, files) in [
        (
            "--modules 6 --episodes 60 --steps 30 --seed 3",
            &["curve.csv"][..],
        ),
        (
            "--modules 20 --episodes 12 --steps 20 --seed 5",
            &["curve.csv"],
        ),
        (
            "--modules 4 --episodes 40 --steps 20 --seed 9 --learning independent",
            &["curve.csv"],
        ),
        (
            "--modules 5 --episodes 30 --steps 20 --seed 4 --algorithm llgaps --features moore2-144",
            &["curve.csv"],
        ),
        (
            "--algorithm igaps --modules 6 --episodes 90 --steps 20 --seed 3",
            &["curve.csv", "stages.csv"],
        ),
    ] {
        let s = Scratch::new("rounds-eq");
        let cfg = config(args);
        engine(&cfg, &s.join("engine"));
        threads(&cfg, &s.join("swarm"), &batched(), &[]).expect("batched swarm on threads");
        for f in files {
            assert_eq!(
                read(&s.join("swarm"), f),
                read(&s.join("engine"), f),
                "{args}: {f}"
            );
        }
        assert_eq!(
            params(&s.join("swarm"), "policy.bin"),
            params(&s.join("engine"), "policy.bin"),
            "{args}"
        );
    }
}

/// What the swarm refuses in turns it refuses in batched rounds (forged names, floods of
/// stale steps and duplicates, garbage, forged orders and counters): the curve is the
/// engine's. A crash, a hang and a vanished endpoint fail the agent as in turns.
#[test]
fn batched_rounds_survive_the_faults_turns_survive() {
    let s = Scratch::new("rounds-refused");
    let cfg = config(FAULTY);
    engine(&cfg, &s.join("engine"));
    let want = read(&s.join("engine"), "curve.csv");
    let mut opts = batched();
    opts.on_agent_failure = OnAgentFailure::Abort;
    for (i, fault) in [
        (0, Fault::Garbage),
        (3, Fault::ClaimId(1)),
        (0, Fault::ClaimIdLate(3)),
        (1, Fault::ForgeCtrl(2)),
        (0, Fault::ForgeCounts(2)),
        (1, Fault::Flood(60)),
    ] {
        let dir = s.join(&format!("{fault:?}"));
        threads(&cfg, &dir, &opts, &[(i, fault)]).unwrap_or_else(|e| panic!("{fault:?}: {e:#}"));
        assert_eq!(
            read(&dir, "curve.csv"),
            want,
            "{fault:?}: the curve is untouched"
        );
    }
    for (policy, fault, at, mark) in [
        (
            OnAgentFailure::Restart,
            Fault::CrashAt(12),
            12,
            "agent-1-died;agent-1-restarted",
        ),
        (
            OnAgentFailure::Inert,
            Fault::CrashAt(12),
            12,
            "agent-1-died;inert",
        ),
        (
            OnAgentFailure::Restart,
            Fault::VanishAt(7),
            7,
            "agent-1-died;agent-1-restarted",
        ),
        (
            OnAgentFailure::Inert,
            Fault::HangAt(5),
            5,
            "agent-1-died;inert",
        ),
    ] {
        let (curve, marked) = faulty_with(FAULTY, policy, (1, fault), RoundProtocol::Batched);
        assert_eq!(curve.lines().count(), 21, "{fault:?}: every episode ran");
        assert_eq!(marked.len(), 1, "{fault:?}: {curve}");
        assert!(
            marked[0].starts_with(&format!("{at},")),
            "{fault:?}: {marked:?}"
        );
        assert!(
            marked[0].ends_with(&format!(",{mark}")),
            "{fault:?}: {marked:?}"
        );
    }
}

/// The real binaries with `--rounds batched`: the engine's curve and parameters, and the
/// run's messages.csv says how many turns were asked again (some, not all).
#[test]
fn the_swarm_in_batched_rounds_equals_the_engine() {
    let s = Scratch::new("rounds-bin");
    let args = [
        "--modules",
        "6",
        "--episodes",
        "30",
        "--steps",
        "25",
        "--seed",
        "11",
    ];
    let engine_out = s.join("engine").display().to_string();
    let swarm_out = s.join("swarm").display().to_string();
    let run_id = unique("rounds");
    let mut a = vec!["train", "--out", &engine_out];
    a.extend_from_slice(&args);
    run("coordinator", &a).ok();
    let mut b = vec![
        "swarm", "--out", &swarm_out, "--run-id", &run_id, "--rounds", "batched",
    ];
    b.extend_from_slice(&args);
    let r = run("coordinator", &b).ok();
    assert_eq!(
        read(&s.join("swarm"), "curve.csv"),
        read(&s.join("engine"), "curve.csv"),
        "{}",
        r.stdout()
    );
    assert_eq!(
        params(&s.join("swarm"), "policy.bin"),
        params(&s.join("engine"), "policy.bin")
    );
    // messages.csv: per episode the world's turn frames (a round start per module and
    // round, and the rechecks) and the rechecks.
    let text = read(&s.join("swarm"), "messages.csv");
    let mut lines = text.lines();
    assert_eq!(
        lines.next(),
        Some(coordinator::swarm::traffic::MESSAGES_HEADER)
    );
    let (mut frames, mut rechecks) = (0u64, 0u64);
    for l in lines {
        let v: Vec<u64> = l.split(',').map(|x| x.parse().expect("a count")).collect();
        assert_eq!(v[5], 25 * 6 + v[6], "{l}");
        frames += v[5];
        rechecks += v[6];
    }
    assert_eq!(frames, 30 * 25 * 6 + rechecks);
    assert!(
        rechecks > 0 && rechecks < 30 * 25 * 6,
        "{rechecks} rechecks"
    );
    crate::swarm::assert_nothing_left(&run_id);
}
