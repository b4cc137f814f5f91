//! Reliability: checkpoints and resuming after SIGKILL or Ctrl-C, dead and misbehaving
//! agents (inert, restart, abort), a dead world-server, bad checkpoints. Real processes,
//! real signals; each test in its own iceoryx2 namespace.

use crate::swarm::{assert_nothing_left, processes_with};
use integration_tests::{run, signal, start, unique, wait_for, Scratch};
use std::time::{Duration, Instant};

/// The pid of run `run_id`'s process whose command line contains `what`.
pub(crate) fn pid_of(run_id: &str, what: &str) -> String {
    let mut pid = String::new();
    wait_for(what, 30, || {
        if let Some(p) = processes_with(run_id)
            .into_iter()
            .find(|p| p.contains(what))
        {
            pid = p.split(':').next().unwrap_or_default().to_string();
            true
        } else {
            false
        }
    });
    pid
}

fn unix_ms() -> u128 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .expect("clock")
        .as_millis()
}

/// The coordinator's "agent i failed ... at unix ms T" line: T.
fn detected_at(stderr: &str) -> Option<u128> {
    let line = stderr
        .lines()
        .find(|l| l.contains("failed (") && l.contains("unix ms"))?;
    line.rsplit(' ').next()?.trim().parse().ok()
}

fn curve(dir: &std::path::Path) -> String {
    std::fs::read_to_string(dir.join("curve.csv")).expect("curve.csv")
}

const RUN: [&str; 8] = [
    "--modules",
    "4",
    "--episodes",
    "3000",
    "--steps",
    "20",
    "--seed",
    "5",
];

#[test]
fn train_killed_with_sigkill_resumes_to_the_uninterrupted_curve() {
    let s = Scratch::new("rel-train");
    let whole = s.join("whole");
    let cut = s.join("cut");
    let w = whole.display().to_string();
    let c = cut.display().to_string();
    let mut args = vec!["train", "--episodes", "60000", "--checkpoint-every", "500"];
    args.extend_from_slice(&RUN[..2]);
    run("coordinator", &[&args[..], &["--out", &w]].concat()).ok();
    let mut child = start(&[&args[..], &["--out", &c]].concat());
    wait_for("a checkpoint", 30, || cut.join("checkpoint.bin").exists());
    std::thread::sleep(Duration::from_millis(100));
    child.kill().expect("SIGKILL");
    let st = child.wait().expect("wait");
    assert!(!st.success());
    let part = curve(&cut).lines().count();
    run("coordinator", &["train", "--resume", &c]).ok();
    assert_eq!(
        curve(&whole),
        curve(&cut),
        "resumed after a cut at {part} lines"
    );
    assert_eq!(
        std::fs::read(whole.join("policy.bin")).expect("policy"),
        std::fs::read(cut.join("policy.bin")).expect("policy")
    );
}

#[test]
fn train_stopped_with_ctrl_c_checkpoints_and_resumes_exactly() {
    let s = Scratch::new("rel-int");
    let whole = s.join("whole");
    let cut = s.join("cut");
    let (w, c) = (whole.display().to_string(), cut.display().to_string());
    let args = [
        "train",
        "--modules",
        "4",
        "--episodes",
        "60000",
        "--checkpoint-every",
        "0",
    ];
    run("coordinator", &[&args[..], &["--out", &w]].concat()).ok();
    let child = start(&[&args[..], &["--out", &c]].concat());
    wait_for("run.toml", 30, || cut.join("run.toml").exists());
    std::thread::sleep(Duration::from_millis(200));
    signal(&child.id().to_string(), "-INT");
    let out = child.wait_with_output().expect("wait");
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains("interrupted after"), "{err}");
    run("coordinator", &["train", "--resume", &c]).ok();
    assert_eq!(curve(&whole), curve(&cut));
}

/// Trains `run_args` in-process into `engine/`, runs them as a swarm into `cut/` with a
/// checkpoint every `every` episodes, SIGKILLs the coordinator `after` its first
/// checkpoint, waits for the orphaned world-server and agents to leave on their own,
/// resumes, and checks the resumed curve equals the engine's and nothing is left.
fn kill_the_coordinator_and_resume(
    tag: &str,
    run_args: &[&str],
    every: &str,
    after: Duration,
) -> Scratch {
    let s = Scratch::new(tag);
    let run_id = unique(tag);
    let engine = s.join("engine");
    let cut = s.join("cut");
    let (e, c) = (engine.display().to_string(), cut.display().to_string());
    run(
        "coordinator",
        &[&["train", "--out", &e][..], run_args].concat(),
    )
    .ok();
    let mut child = start(
        &[
            &[
                "swarm",
                "--out",
                &c,
                "--run-id",
                &run_id,
                "--checkpoint-every",
                every,
            ][..],
            run_args,
        ]
        .concat(),
    );
    wait_for("a swarm checkpoint", 60, || {
        cut.join("checkpoint.bin").exists()
    });
    std::thread::sleep(after);
    child.kill().expect("SIGKILL the coordinator");
    child.wait().expect("wait");
    // The orphans notice and leave on their own.
    let t0 = Instant::now();
    wait_for("the orphaned processes to exit", 20, || {
        processes_with(&run_id).is_empty()
    });
    eprintln!(
        "orphans gone {:?} after the coordinator's SIGKILL",
        t0.elapsed()
    );
    run(
        "coordinator",
        &["swarm", "--resume", &c, "--run-id", &run_id],
    )
    .ok();
    assert_eq!(curve(&engine), curve(&cut), "resumed swarm = engine");
    assert_nothing_left(&run_id);
    s
}

#[test]
fn swarm_coordinator_killed_with_sigkill_resumes_to_the_engine_curve() {
    let run_args = [
        "--modules",
        "4",
        "--episodes",
        "2000",
        "--steps",
        "20",
        "--seed",
        "3",
    ];
    kill_the_coordinator_and_resume("relsw", &run_args, "25", Duration::from_millis(150));
}

/// A swarm run in which `victim` is SIGKILLed mid-run; returns (curve, stderr, latency).
/// The run is long enough (T = 100) that the kill, after the first checkpoint, comes
/// before its end even on a loaded machine (at T = 20 a faster transport and planned
/// rounds finished it in 0.3-0.4 s, sometimes before the kill).
fn kill_an_agent(tag: &str, policy: &str) -> (String, String, Option<u128>, bool) {
    let s = Scratch::new(tag);
    let run_id = unique(tag);
    let out = s.join("out");
    let o = out.display().to_string();
    let child = start(&[
        "swarm",
        "--modules",
        "4",
        "--episodes",
        "600",
        "--steps",
        "100",
        "--checkpoint-every",
        "50",
        "--out",
        &o,
        "--run-id",
        &run_id,
        "--on-agent-failure",
        policy,
    ]);
    let victim = pid_of(&run_id, "--module 2");
    wait_for("a checkpoint", 60, || out.join("checkpoint.bin").exists());
    let killed = unix_ms();
    signal(&victim, "-9");
    let res = child.wait_with_output().expect("wait");
    let err = String::from_utf8_lossy(&res.stderr).into_owned();
    let latency = detected_at(&err).map(|t| t.saturating_sub(killed));
    let text = std::fs::read_to_string(out.join("curve.csv")).unwrap_or_default();
    assert_nothing_left(&run_id);
    (text, err, latency, res.status.success())
}

#[test]
fn a_killed_agent_becomes_an_inert_block_and_the_run_goes_on() {
    let (curve, err, latency, ok) = kill_an_agent("rel-inert", "inert");
    assert!(ok, "{err}");
    eprintln!("inert: detected {latency:?} ms after SIGKILL");
    assert!(latency.is_some_and(|l| l < 2000), "{latency:?} {err}");
    assert_eq!(curve.lines().count(), 601);
    let marked: Vec<&str> = curve
        .lines()
        .filter(|l| !l.ends_with(','))
        .skip(1)
        .collect();
    assert_eq!(marked.len(), 1, "one episode marked: {marked:?}");
    assert!(marked[0].ends_with("agent-2-died;inert"), "{marked:?}");
    // The robot still has 4 modules and the reward counts them all.
    assert!(curve
        .lines()
        .skip(1)
        .all(|l| l.split(',').nth(1) == Some("4")));
}

#[test]
fn a_killed_agent_is_restarted_from_its_checkpoint() {
    let (curve, err, latency, ok) = kill_an_agent("rel-restart", "restart");
    assert!(ok, "{err}");
    eprintln!("restart: detected {latency:?} ms after SIGKILL");
    assert!(latency.is_some_and(|l| l < 2000), "{latency:?} {err}");
    assert_eq!(curve.lines().count(), 601);
    let marked: Vec<&str> = curve
        .lines()
        .filter(|l| !l.ends_with(','))
        .skip(1)
        .collect();
    assert_eq!(marked.len(), 1, "{marked:?}");
    assert!(
        marked[0].ends_with("agent-2-died;agent-2-restarted"),
        "{marked:?}"
    );
}

#[test]
fn a_killed_agent_with_abort_stops_cleanly() {
    let (_, err, latency, ok) = kill_an_agent("rel-abort", "abort");
    assert!(!ok);
    eprintln!("abort: detected {latency:?} ms after SIGKILL");
    assert!(err.contains("--on-agent-failure abort"), "{err}");
}

fn misbehaving(
    tag: &str,
    spec: &str,
    policy: &str,
    episodes: &str,
) -> (integration_tests::Run, Scratch) {
    misbehaving_with(tag, spec, policy, episodes, &[])
}

/// As [`misbehaving`], with more arguments for `coordinator swarm`.
fn misbehaving_with(
    tag: &str,
    spec: &str,
    policy: &str,
    episodes: &str,
    extra: &[&str],
) -> (integration_tests::Run, Scratch) {
    let s = Scratch::new(tag);
    let run_id = unique(tag);
    let o = s.join("out").display().to_string();
    let r = run(
        "coordinator",
        &[
            &[
                "swarm",
                "--modules",
                "4",
                "--episodes",
                episodes,
                "--steps",
                "20",
                "--seed",
                "9",
                "--checkpoint-every",
                "10",
                "--out",
                &o,
                "--run-id",
                &run_id,
                "--on-agent-failure",
                policy,
                "--agent-timeout-ms",
                "1000",
                "--agent-misbehave",
                spec,
            ][..],
            extra,
        ]
        .concat(),
    );
    assert_nothing_left(&run_id);
    (r, s)
}

/// The engine's curve of the run [`misbehaving`] makes (4 modules, 20 steps, seed 9),
/// without the fault: what a fault the swarm refuses must leave unchanged.
fn engine_curve_of_misbehaving(tag: &str, episodes: &str) -> String {
    let s = Scratch::new(tag);
    let e = s.join("engine").display().to_string();
    run(
        "coordinator",
        &[
            "train",
            "--modules",
            "4",
            "--episodes",
            episodes,
            "--steps",
            "20",
            "--seed",
            "9",
            "--out",
            &e,
        ],
    )
    .ok();
    curve(&s.join("engine"))
}

/// The faults themselves live in the tests' faulty peer (`fault-agent`), whose typed
/// parse refuses a spec that is not one (`crash-at:x` used to crash at episode 0); the
/// coordinator says what the peer said. The protocol's answers to faults are tested on
/// threads (protocol.rs); the ones here need real processes.
#[test]
fn a_bad_fault_spec_is_refused_with_a_clear_error() {
    let (r, _s) = misbehaving("rel-bad-fault", "1=crash-at:x", "abort", "5");
    r.fails()
        .stderr_has("agent 1 died during start-up")
        .stderr_has("--fault crash-at:x")
        .stderr_has("`x` is not a number");
}

#[test]
fn a_crashing_agent_is_restarted() {
    let (r, s) = misbehaving("rel-crash", "1=crash-at:15", "restart", "40");
    let r = r.ok();
    let c = curve(&s.join("out"));
    assert!(
        c.contains("agent-1-died;agent-1-restarted"),
        "{c}\n{}",
        r.stderr()
    );
    assert_eq!(c.lines().count(), 41);
}

#[test]
fn a_killed_world_server_stops_the_run_cleanly_and_it_resumes() {
    let s = Scratch::new("rel-world");
    let run_id = unique("relw");
    let engine = s.join("engine");
    let out = s.join("out");
    let (e, o) = (engine.display().to_string(), out.display().to_string());
    let run_args = [
        "--modules",
        "4",
        "--episodes",
        "1500",
        "--steps",
        "20",
        "--seed",
        "4",
    ];
    run(
        "coordinator",
        &[&["train", "--out", &e][..], &run_args].concat(),
    )
    .ok();
    let child = start(
        &[
            &[
                "swarm",
                "--out",
                &o,
                "--run-id",
                &run_id,
                "--checkpoint-every",
                "20",
                "--world-restarts",
                "0",
            ][..],
            &run_args,
        ]
        .concat(),
    );
    let world = pid_of(&run_id, "world-server");
    wait_for("a checkpoint", 60, || out.join("checkpoint.bin").exists());
    let t0 = Instant::now();
    signal(&world, "-9");
    let res = child.wait_with_output().expect("wait");
    eprintln!("world killed: coordinator exited after {:?}", t0.elapsed());
    let err = String::from_utf8_lossy(&res.stderr);
    assert_eq!(res.status.code(), Some(1), "{err}");
    assert!(err.contains("world-server"), "{err}");
    assert_nothing_left(&run_id);
    run(
        "coordinator",
        &["swarm", "--resume", &o, "--run-id", &run_id],
    )
    .ok();
    assert_eq!(curve(&engine), curve(&out));
    assert_nothing_left(&run_id);
}

#[test]
fn damaged_checkpoints_are_refused_with_a_clear_error() {
    let s = Scratch::new("rel-bad-ck");
    let o = s.join("out");
    let os = o.display().to_string();
    run(
        "coordinator",
        &["train", "--modules", "4", "--episodes", "50", "--out", &os],
    )
    .ok();
    let ck = o.join("checkpoint.bin");
    let good = std::fs::read(&ck).expect("checkpoint");
    let cases: Vec<(&str, Vec<u8>)> = vec![
        ("truncated", good[..good.len() / 2].to_vec()),
        ("checksum mismatch", {
            let mut b = good.clone();
            let i = b.len() - 10;
            b[i] ^= 1;
            b
        }),
        ("format version", {
            let mut b = good.clone();
            b[8] = 7;
            b
        }),
        ("not a checkpoint", b"hello".to_vec()),
    ];
    for (needle, bytes) in cases {
        std::fs::write(&ck, &bytes).expect("write");
        run("coordinator", &["train", "--resume", &os])
            .fails()
            .stderr_has(needle)
            .stderr_has("checkpoint.bin");
    }
    // Another run's checkpoint (another seed) is refused too.
    std::fs::write(&ck, &good).expect("write");
    let toml = std::fs::read_to_string(o.join("run.toml")).expect("run.toml");
    std::fs::write(o.join("run.toml"), toml.replace("seed = 1", "seed = 2")).expect("write");
    run("coordinator", &["train", "--resume", &os])
        .fails()
        .stderr_has("another configuration");
}

#[test]
fn an_independent_swarm_resumed_after_sigkill_equals_the_engine() {
    let run_args = [
        "--modules",
        "4",
        "--episodes",
        "1500",
        "--steps",
        "20",
        "--seed",
        "6",
        "--learning",
        "independent",
    ];
    let s = kill_the_coordinator_and_resume("relind", &run_args, "20", Duration::ZERO);
    let (engine, cut) = (s.join("engine"), s.join("cut"));
    for id in 0..4 {
        let p = format!("policies/module-{id}.bin");
        let load = |d: &std::path::Path| {
            shared::policy_file::PolicyFile::load(&d.join(&p))
                .expect("policy")
                .params
        };
        assert_eq!(load(&engine), load(&cut), "{p}");
    }
}

/// The asynchronous swarm with agent 1 crashing at the start of episode 12.
fn async_fault(tag: &str, spec: &str, policy: &str) -> (integration_tests::Run, Scratch) {
    misbehaving_with(tag, spec, policy, "30", &["--execution", "async"])
}

fn marked(curve: &str) -> Vec<&str> {
    curve
        .lines()
        .skip(1)
        .filter(|l| !l.ends_with(','))
        .collect()
}

#[test]
fn a_flooding_agent_is_refused_and_the_curve_is_unchanged() {
    // 200 bogus frames after each of agent 1's actions (stale steps, the current step in
    // other modules' names, duplicates of its own action): about 10 times the world's
    // hot-frame inbox (`hot_buffer_size(5)` = 21 frames) per turn.
    let want = engine_curve_of_misbehaving("rel-flood-ref", "20");
    let t0 = Instant::now();
    // In turns (one action per turn frame): the flood comes after each of agent 1's
    // actions. (Planned rounds send an action plan per look, rounds.rs floods them.)
    let turns = ["--rounds", "turns"];
    let (clean, cs) = misbehaving_with("rel-flood-clean", "1=none", "abort", "20", &turns);
    let clean_time = t0.elapsed();
    clean.ok();
    assert_eq!(curve(&cs.join("out")), want);
    let t0 = Instant::now();
    let (r, sc) = misbehaving_with("rel-flood", "1=flood:200", "abort", "20", &turns);
    let flood_time = t0.elapsed();
    let r = r.ok();
    eprintln!("flood: clean run {clean_time:?}, with the flooder {flood_time:?}");
    assert_eq!(curve(&sc.join("out")), want, "{}", r.stderr());
    let world = std::fs::read_to_string(sc.join("out/logs/world.log")).expect("world.log");
    assert!(
        world.contains("requests refused in this episode"),
        "{world}"
    );
    assert!(world.contains("requests refused over the run"), "{world}");
    // 200 frames after each of agent 1's 20 x 20 actions, every one refused, and the
    // coordinator says so at the end (as of the last episode's end: the flood after the
    // very last action may come later).
    let err = r.stderr();
    let told: u64 = err
        .split("the world-server refused ")
        .nth(1)
        .and_then(|t| t.split(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no refusal count in the coordinator's output\n{err}"));
    assert!((79_800..=80_000).contains(&told), "{told}\n{err}");
}

#[test]
fn a_flooding_agent_in_an_asynchronous_run_is_refused_and_the_accounting_holds() {
    // After each of agent 1's actions 100 bogus frames: duplicates, stale observations,
    // observations and actions in other modules' names. The coordinator fails the run if
    // an episode's accounting is off (requests != 4 x T, or moves applied != moves the
    // agents were told of): an action taken in another module's name would do that.
    let (r, s) = async_fault("rel-async-flood", "1=flood:100", "abort");
    let r = r.ok();
    let c = curve(&s.join("out"));
    assert_eq!(c.lines().count(), 31, "{c}\n{}", r.stderr());
    assert!(marked(&c).is_empty(), "{c}");
    let world = std::fs::read_to_string(s.join("out/logs/world.log")).expect("world.log");
    assert!(world.contains("requests refused over the run"), "{world}");
}

#[test]
fn asynchronous_run_with_a_crashing_agent_and_abort_stops_the_world_mid_episode() {
    let t0 = Instant::now();
    let (r, s) = async_fault("rel-async-abort", "1=crash-at:12", "abort");
    eprintln!("async crash, abort: run took {:?}", t0.elapsed());
    r.fails().stderr_has("--on-agent-failure abort");
    // The world-server took the coordinator's Shutdown in the middle of episode 12
    // (before, it ignored it and gave up only after its turn timeout).
    let world = std::fs::read_to_string(s.join("out/logs/world.log")).expect("world.log");
    assert!(
        world.contains("shut down by the coordinator mid-episode"),
        "{world}"
    );
}
