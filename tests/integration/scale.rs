//! Hundreds of agent processes on one host (issue 23): waiting costs nothing, the run
//! completes with the engine's curve, and nothing is left behind.
//!
//! Before the fix every waiting agent scanned every node of the run (iceoryx2's
//! `Node::list`) every few seconds: at 100 idle agents the swarm used 40 % of a core, at
//! 300 the run stalled with every process runnable (docs/results/scale-diagnosis.txt).
//! This test stops the coordinator after the first episode and counts the CPU the
//! agents use meanwhile: a scan per agent shows at once, whatever the machine's speed.
//! It asserts no time, only CPU shares with a wide margin.

use crate::swarm::{assert_nothing_left, processes_with};
use integration_tests::{run, signal, start, unique, wait_for, Scratch};
use std::time::{Duration, Instant};

const AGENTS: u32 = 200;

/// CPU ticks (user + system, in clock ticks) a process used so far; 0 if it is gone.
fn cpu_ticks(pid: &str) -> u64 {
    let Ok(stat) = std::fs::read_to_string(format!("/proc/{pid}/stat")) else {
        return 0;
    };
    let Some((_, rest)) = stat.rsplit_once(')') else {
        return 0;
    };
    let f: Vec<&str> = rest.split_whitespace().collect();
    // Fields 14 and 15 of stat are the 12th and 13th after the command name.
    let t = |i: usize| f.get(i).and_then(|v| v.parse::<u64>().ok()).unwrap_or(0);
    t(11) + t(12)
}

/// Clock ticks per second of /proc/PID/stat (Linux's USER_HZ, 100 on every
/// architecture it runs on).
const TICKS_PER_SECOND: f64 = 100.0;

#[test]
fn two_hundred_idle_agents_cost_nothing_and_the_run_ends_clean() {
    let tag = "scale200";
    let s = Scratch::new(tag);
    let run_id = unique(tag);
    let engine_out = s.join("engine").display().to_string();
    let swarm_out = s.join("swarm").display().to_string();
    let n = AGENTS.to_string();
    let common = ["--modules", &n, "--episodes", "4", "--seed", "1"];
    let mut a = vec!["train", "--out", &engine_out];
    a.extend_from_slice(&common);
    run("coordinator", &a).ok();

    let mut b = vec!["swarm", "--out", &swarm_out, "--run-id", &run_id];
    b.extend_from_slice(&common);
    let child = start(&b);
    let coordinator = child.id().to_string();
    let curve = s.join("swarm/curve.csv");
    // Every agent up and the first episode played (generous: start-up on a busy 2-core
    // CI machine).
    wait_for("the first episode", 240, || {
        std::fs::read_to_string(&curve).is_ok_and(|c| c.lines().count() >= 2)
    });
    signal(&coordinator, "-STOP");
    std::thread::sleep(Duration::from_millis(1500));
    let agents: Vec<String> = processes_with(&run_id)
        .into_iter()
        .filter(|p| p.contains("/agent "))
        .filter_map(|p| p.split(':').next().map(str::to_string))
        .collect();
    assert!(
        agents.len() >= AGENTS as usize,
        "{} agent processes of {AGENTS}",
        agents.len()
    );
    let t0 = Instant::now();
    let before: u64 = agents.iter().map(|p| cpu_ticks(p)).sum();
    std::thread::sleep(Duration::from_secs(5));
    let after: u64 = agents.iter().map(|p| cpu_ticks(p)).sum();
    let secs = t0.elapsed().as_secs_f64();
    signal(&coordinator, "-CONT");
    let share = (after - before) as f64 / TICKS_PER_SECOND / secs;
    // Measured: 0.4 % of a core for 300 idle agents; before the fix 40 % for 100 (and
    // a saturated core at 200). The bound leaves room for a slow machine.
    assert!(
        share < 0.10,
        "{AGENTS} idle agents used {:.1} % of a core over {secs:.1} s (the coordinator stopped)",
        100.0 * share
    );
    let out = child.wait_with_output().expect("the swarm's coordinator");
    assert!(
        out.status.success(),
        "the swarm failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let engine = std::fs::read_to_string(s.join("engine/curve.csv")).expect("engine curve");
    let swarm = std::fs::read_to_string(&curve).expect("swarm curve");
    assert_eq!(
        engine, swarm,
        "the swarm must compute the engine's curve exactly"
    );
    wait_for("every process and file of the run gone", 30, || {
        processes_with(&run_id).is_empty()
    });
    assert_nothing_left(&run_id);
}
