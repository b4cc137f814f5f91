//! Where the swarm's processes run (`coordinator swarm --placement`): the cores each
//! world-server and agent process was allowed, read from `/proc/PID/status`
//! (`Cpus_allowed_list`) while the run goes on, IGAPS's later agents and restarted
//! agents included. A placement holds from the start-up's end (every process registered)
//! to the run's: before and after it the processes may run on the coordinator's cores,
//! and those started meanwhile start on the placement's.

use crate::swarm::assert_nothing_left;
use integration_tests::{bin, unique, Scratch};
use shared::cpus::CpuSet;
use std::collections::BTreeMap;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// What the test saw of one process of the run.
#[derive(Debug, Default)]
struct Seen {
    /// Its name (`comm`) when last seen.
    comm: String,
    /// The module it runs (`--module`), for an agent.
    module: Option<u32>,
    /// Every `Cpus_allowed_list` it was seen with, in the order first seen.
    lists: Vec<String>,
}

/// Runs `coordinator swarm ARGS --run-id ID --out DIR` to its end, looking at the run's
/// processes every 2 ms; returns the coordinator's stderr and what was seen of each
/// process other than the coordinator, by pid.
fn watch(tag: &str, args: &[&str]) -> (String, BTreeMap<u32, Seen>) {
    let s = Scratch::new(tag);
    let run_id = unique(tag);
    let out = s.join("out").display().to_string();
    let mut child = Command::new(bin("coordinator"))
        .args(["swarm", "--run-id", &run_id, "--out", &out])
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start coordinator");
    let me = child.id();
    let mut seen: BTreeMap<u32, Seen> = BTreeMap::new();
    let t0 = Instant::now();
    let status = loop {
        if let Some(st) = child.try_wait().expect("try_wait") {
            break st;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(120),
            "the run took too long"
        );
        for (pid, comm, module, list) in processes_of(&run_id) {
            if pid == me {
                continue;
            }
            let e = seen.entry(pid).or_default();
            e.comm = comm;
            e.module = module;
            if !e.lists.contains(&list) {
                e.lists.push(list);
            }
        }
        std::thread::sleep(Duration::from_millis(2));
    };
    let mut err = String::new();
    std::io::Read::read_to_string(&mut child.stderr.take().expect("stderr"), &mut err)
        .expect("stderr");
    assert!(status.success(), "{status}\n{err}");
    assert_nothing_left(&run_id);
    (err, seen)
}

/// (pid, comm, `--module`, Cpus_allowed_list) of the live processes whose command line
/// names `run_id`.
fn processes_of(run_id: &str) -> Vec<(u32, String, Option<u32>, String)> {
    let mut out = Vec::new();
    let Ok(dir) = std::fs::read_dir("/proc") else {
        return out;
    };
    for e in dir.flatten() {
        let Some(pid) = e.file_name().to_str().and_then(|s| s.parse::<u32>().ok()) else {
            continue;
        };
        let Ok(cmd) = std::fs::read(format!("/proc/{pid}/cmdline")) else {
            continue;
        };
        let cmd = String::from_utf8_lossy(&cmd);
        if !cmd.contains(run_id) {
            continue;
        }
        let args: Vec<&str> = cmd.split('\0').collect();
        let module = args
            .windows(2)
            .find(|w| w[0] == "--module")
            .and_then(|w| w[1].parse().ok());
        let Ok(status) = std::fs::read_to_string(format!("/proc/{pid}/status")) else {
            continue;
        };
        let field = |name: &str| {
            status
                .lines()
                .find_map(|l| l.strip_prefix(name))
                .map(|v| v.trim().to_string())
        };
        if let (Some(comm), Some(list)) = (field("Name:"), field("Cpus_allowed_list:")) {
            out.push((pid, comm, module, list));
        }
    }
    out
}

/// The processes named `comm` (their pids).
fn named<'a>(seen: &'a BTreeMap<u32, Seen>, comm: &str) -> Vec<(&'a u32, &'a Seen)> {
    seen.iter().filter(|(_, s)| s.comm == comm).collect()
}

/// The lists a process was seen with while the run went on: without the test's own
/// cores at the end (the run's end gives every process the coordinator's cores back).
fn held(s: &Seen) -> Vec<String> {
    let mine = allowed().to_string();
    let mut l = s.lists.clone();
    if l.len() > 1 && l.last() == Some(&mine) {
        l.pop();
    }
    l
}

/// Every world-server and agent process seen was seen allowed `want` while the run went
/// on ([`held`]), and before that at most the test's own cores (its start-up, before the
/// placement held); the `agent` processes of the modules `later` (started after the
/// start-up) were only ever seen allowed `want` then.
fn all_on(seen: &BTreeMap<u32, Seen>, want: &CpuSet, later: &[u32]) {
    let (want, mine) = (want.to_string(), allowed().to_string());
    let mut late = 0;
    for (pid, s) in seen {
        if s.comm == "world-server" || s.comm == "agent" || s.comm == "fault-agent" {
            let started_later = s.comm == "agent" && s.module.is_some_and(|m| later.contains(&m));
            late += usize::from(started_later);
            let lists = held(s);
            let ok = if started_later {
                lists == [want.clone()]
            } else {
                lists == [want.clone()] || lists == [mine.clone(), want.clone()]
            };
            assert!(
                ok,
                "pid {pid} ({}, module {:?}): {:?}",
                s.comm, s.module, s.lists
            );
        }
    }
    assert!(
        late >= later.len(),
        "the later agents were not seen: {seen:#?}"
    );
}

fn allowed() -> CpuSet {
    CpuSet::of_this_thread().expect("this test's affinity")
}

const RUN: [&str; 8] = [
    "--modules",
    "4",
    "--episodes",
    "40",
    "--steps",
    "20",
    "--seed",
    "9",
];

#[test]
fn a_synchronous_swarm_runs_on_one_core_restarted_agents_too() {
    let (err, seen) = watch(
        "place-sync",
        &[
            &RUN[..],
            &[
                "--checkpoint-every",
                "10",
                "--agent-misbehave",
                "1=crash-at:15",
                "--on-agent-failure",
                "restart",
            ],
        ]
        .concat(),
    );
    assert!(err.contains("placement one-core (synchronous run"), "{err}");
    let world = named(&seen, "world-server");
    assert_eq!(world.len(), 1, "{seen:#?}");
    // It started on the test's cores, and moved once all had registered.
    let held = held(world[0].1);
    let core = CpuSet::parse(held.last().expect("a list")).expect("a core list");
    assert_eq!(core.len(), 1, "one core: {core}");
    assert!(
        allowed().contains(core.last()),
        "{core} not among {}",
        allowed()
    );
    assert!(
        err.contains(&format!("every process on core {core}")),
        "{err}"
    );
    // 4 agents, one of them the faulty peer, and the agent that took module 1 over.
    let agents = named(&seen, "agent").len() + named(&seen, "fault-agent").len();
    assert!(
        agents >= 5,
        "the restarted agent was not seen: {seen:#?}\n{err}"
    );
    assert!(err.contains("restart"), "{err}");
    // The agent that took module 1 over started after the start-up: on the core at once.
    all_on(&seen, &core, &[1]);
}

#[test]
fn igaps_later_agents_run_on_the_cores_asked_for() {
    let core = CpuSet::one(allowed().cores()[0]);
    let list = core.to_string();
    let (err, seen) = watch(
        "place-igaps",
        &[&crate::stages::POOLED[..], &["--placement", &list]].concat(),
    );
    assert!(
        err.contains(&format!("placement {list} (synchronous run; asked for)")),
        "{err}"
    );
    assert_eq!(named(&seen, "world-server").len(), 1, "{seen:#?}");
    // Stages of 2, 4 and 6 modules: 6 agent processes, 4 of them started between stages.
    assert!(named(&seen, "agent").len() >= 6, "{seen:#?}");
    all_on(&seen, &core, &[2, 3, 4, 5]);
}

#[test]
fn an_asynchronous_swarm_spreads_and_a_core_not_allowed_is_refused() {
    let mine = allowed();
    let (err, seen) = watch(
        "place-async",
        &[&RUN[..], &["--execution", "async"]].concat(),
    );
    assert!(err.contains("placement spread (asynchronous run"), "{err}");
    assert_eq!(named(&seen, "agent").len(), 4, "{seen:#?}");
    all_on(&seen, &mine, &[]);

    let s = Scratch::new("place-bad");
    let out = s.join("out").display().to_string();
    let beyond = (mine.last() + 1).to_string();
    let r = integration_tests::run(
        "coordinator",
        &[
            &["swarm", "--out", &out, "--placement", &beyond][..],
            &RUN[..],
        ]
        .concat(),
    )
    .fails();
    let e = r.stderr();
    assert!(
        e.contains(&format!(
            "--placement {beyond}: this process may only use cores {mine}"
        )),
        "{e}"
    );
    let r = integration_tests::run(
        "coordinator",
        &[
            &["swarm", "--out", &out, "--placement", "two"][..],
            &RUN[..],
        ]
        .concat(),
    )
    .fails();
    assert!(
        r.stderr().contains("one-core, spread or a list of cores"),
        "{}",
        r.stderr()
    );
}
