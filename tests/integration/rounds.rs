//! The synchronous round protocol (world/src/server/rounds.rs) in its two settings:
//! planned rounds (`--rounds plans`: each module's actions planned for the rounds to
//! come, with tables, asked again only when its view changed or the plan ran out) and
//! turns (`--rounds turns`: a horizon of one round, no table, a look and a one-action
//! plan at every turn). The same curve and parameters as the engine, byte for byte, on
//! threads and with the real processes (with a horizon of one round the agent's one draw
//! per round is the engine's one draw per turn); the same faults survived the same way.

use crate::protocol::{
    config, engine, faulty_with, options, params, read, threads, FAULTY, REFUSED_FAULTS,
};
use coordinator::swarm::{OnAgentFailure, SwarmOptions};
use integration_tests::fault::Fault;
use integration_tests::{run, unique, Scratch};
use world::server::RoundProtocol;

/// The two settings (the rest of the suite runs the default, plans, and the faults
/// turns), each of which must give the engine's results.
const PROTOCOLS: [RoundProtocol; 2] = [RoundProtocol::Turns, RoundProtocol::Plans];

fn with(rounds: RoundProtocol) -> SwarmOptions {
    SwarmOptions {
        rounds,
        ..options()
    }
}

/// On threads, rounds in turns and planned give the engine's curve and parameters:
/// pooled and independent GAPS, LLGAPS, IGAPS's stages (agents joining between stages),
/// a robot of 20 modules (many rechecks and many plans that stand),
/// episodes longer than a plan (70 rounds: plans run out) with the eleven actions.
#[test]
fn every_round_protocol_on_threads_equals_the_engine() {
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
        (
            "--modules 4 --episodes 20 --steps 70 --seed 2 --actions async11",
            &["curve.csv"],
        ),
        // longer than a table (TABLE_ROUNDS): a second table mid-episode
        (
            "--modules 5 --episodes 8 --steps 130 --seed 6",
            &["curve.csv"],
        ),
    ] {
        let s = Scratch::new("rounds-eq");
        let cfg = config(args);
        engine(&cfg, &s.join("engine"));
        for rounds in PROTOCOLS {
            let dir = s.join(&format!("swarm-{rounds}"));
            threads(&cfg, &dir, &with(rounds), &[]).expect("swarm on threads");
            for f in files {
                assert_eq!(
                    read(&dir, f),
                    read(&s.join("engine"), f),
                    "{rounds}: {args}: {f}"
                );
            }
            assert_eq!(
                params(&dir, "policy.bin"),
                params(&s.join("engine"), "policy.bin"),
                "{rounds}: {args}"
            );
        }
    }
}

/// In planned rounds an agent answers an episode's first look with the plans of every view
/// it saw (a table), so once its module has seen the views of its walk the world looks
/// again only at new ones: a look per module and episode, and few more. Learning by
/// agreement (no view report at the episode's end) plans view by view.
#[test]
fn planned_rounds_look_again_only_at_views_never_seen() {
    let s = Scratch::new("rounds-tables");
    let looks = |args: &str, dir: &str| -> Vec<u64> {
        let dir = s.join(dir);
        threads(&config(args), &dir, &with(RoundProtocol::Plans), &[]).expect("swarm on threads");
        let m = read(&dir, "messages.csv");
        let mut lines = m.lines();
        let header: Vec<&str> = lines.next().expect("a header").split(',').collect();
        let col = header
            .iter()
            .position(|&h| h == "turn_frames")
            .expect("a turn_frames column");
        lines
            .map(|l| {
                l.split(',')
                    .nth(col)
                    .expect("a field")
                    .parse()
                    .expect("a count")
            })
            .collect()
    };
    let args = "--modules 6 --episodes 60 --steps 30 --seed 3";
    let tabled = looks(args, "pooled");
    assert_eq!(tabled.len(), 60);
    assert!(
        tabled.iter().all(|&f| f >= 6),
        "a look per module at least: {tabled:?}"
    );
    let late: u64 = tabled[40..].iter().sum();
    assert!(
        late < 20 * 6 * 2,
        "the last 20 episodes look less than twice per module: {tabled:?}"
    );
    assert!(
        tabled[0] > 12,
        "the first episode still looks at every new view: {tabled:?}"
    );
    let by_view = looks(&format!("{args} --learning agreement"), "agreement");
    let late_by_view: u64 = by_view[40..].iter().sum();
    assert!(
        late_by_view > 3 * late,
        "without tables a look at every new view: {by_view:?} against {tabled:?}"
    );
}

/// What the swarm refuses in turns it refuses in planned rounds (forged names, floods of
/// stale steps and duplicates, garbage, forged orders and counters; in planned rounds
/// also tables in another module's name, of the wrong length, without the looked-at view,
/// undecodable: an empty table taken would skip the module's turn): the curve is the
/// engine's. A crash, a hang and a vanished endpoint fail the agent alike.
#[test]
fn every_round_protocol_survives_the_faults() {
    let s = Scratch::new("rounds-refused");
    let cfg = config(FAULTY);
    engine(&cfg, &s.join("engine"));
    let want = read(&s.join("engine"), "curve.csv");
    for rounds in PROTOCOLS {
        let mut opts = with(rounds);
        opts.on_agent_failure = OnAgentFailure::Abort;
        for (i, fault) in REFUSED_FAULTS {
            let dir = s.join(&format!("{rounds}-{fault:?}"));
            threads(&cfg, &dir, &opts, &[(i, fault)])
                .unwrap_or_else(|e| panic!("{rounds}: {fault:?}: {e:#}"));
            assert_eq!(
                read(&dir, "curve.csv"),
                want,
                "{rounds}: {fault:?}: the curve is untouched"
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
            let (curve, marked) = faulty_with(FAULTY, policy, (1, fault), rounds);
            assert_eq!(
                curve.lines().count(),
                21,
                "{rounds}: {fault:?}: every episode ran"
            );
            assert_eq!(marked.len(), 1, "{rounds}: {fault:?}: {curve}");
            assert!(
                marked[0].starts_with(&format!("{at},")),
                "{rounds}: {fault:?}: {marked:?}"
            );
            assert!(
                marked[0].ends_with(&format!(",{mark}")),
                "{rounds}: {fault:?}: {marked:?}"
            );
        }
    }
}

/// The real binaries with `--rounds turns` and `--rounds plans`: the engine's curve and
/// parameters, and the run's messages.csv says how many looks the world sent and how
/// many turns were looked at again (in turns a look per turn and none again; in plans
/// some, not all, and far fewer looks than turns).
#[test]
fn the_swarm_in_turns_and_planned_rounds_equals_the_engine() {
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
    let mut a = vec!["train", "--out", &engine_out];
    a.extend_from_slice(&args);
    run("coordinator", &a).ok();
    let turns = 30 * 25 * 6;
    for rounds in ["turns", "plans"] {
        let swarm_out = s.join(rounds).display().to_string();
        let run_id = unique("rounds");
        let mut b = vec![
            "swarm", "--out", &swarm_out, "--run-id", &run_id, "--rounds", rounds,
        ];
        b.extend_from_slice(&args);
        let r = run("coordinator", &b).ok();
        assert_eq!(
            read(&s.join(rounds), "curve.csv"),
            read(&s.join("engine"), "curve.csv"),
            "{rounds}: {}",
            r.stdout()
        );
        assert_eq!(
            params(&s.join(rounds), "policy.bin"),
            params(&s.join("engine"), "policy.bin"),
            "{rounds}"
        );
        // messages.csv: per episode the world's turn frames and the turns asked again.
        let text = read(&s.join(rounds), "messages.csv");
        let mut lines = text.lines();
        assert_eq!(
            lines.next(),
            Some(coordinator::swarm::traffic::MESSAGES_HEADER)
        );
        let (mut frames, mut rechecks) = (0u64, 0u64);
        for l in lines {
            let v: Vec<u64> = l.split(',').map(|x| x.parse().expect("a count")).collect();
            match rounds {
                // a look per module and round, none again
                "turns" => assert_eq!((v[5], v[6]), (25 * 6, 0), "{l}"),
                // a first look per module (a plan covers 30 rounds, the episode has 25),
                // then one per recheck
                _ => assert_eq!(v[5], 6 + v[6], "{l}"),
            }
            frames += v[5];
            rechecks += v[6];
        }
        if rounds == "plans" {
            assert!(
                rechecks > 0 && rechecks < turns && frames < turns / 2,
                "plans: {frames} looks for {turns} turns, {rechecks} again"
            );
        }
        crate::swarm::assert_nothing_left(&run_id);
    }
}
