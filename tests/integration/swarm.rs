//! The distributed swarm: real `coordinator`, `world-server` and `agent` processes over
//! iceoryx2, each test in its own namespace (run id).

use crate::reliability::pid_of;
use integration_tests::{run, signal, start, unique, wait_for, Scratch};
use shared::transport::SwarmLayout;
use transport_ipc as ipc;

/// The processes still running whose command line mentions `needle`.
pub(crate) fn processes_with(needle: &str) -> Vec<String> {
    let mut out = Vec::new();
    let Ok(dir) = std::fs::read_dir("/proc") else {
        return out;
    };
    for e in dir.flatten() {
        let name = e.file_name();
        let Some(pid) = name
            .to_str()
            .filter(|s| s.chars().all(|c| c.is_ascii_digit()))
        else {
            continue;
        };
        if let Ok(cmd) = std::fs::read(format!("/proc/{pid}/cmdline")) {
            let cmd = String::from_utf8_lossy(&cmd).replace('\0', " ");
            if cmd.contains(needle) {
                out.push(format!("{pid}: {cmd}"));
            }
        }
    }
    out
}

/// Nothing of run `run_id` is left: no process, no iceoryx2 file.
pub(crate) fn assert_nothing_left(run_id: &str) {
    let procs = processes_with(run_id);
    assert!(procs.is_empty(), "processes left behind: {procs:#?}");
    let files = ipc::run_resources(&SwarmLayout::new(run_id, 1, 4096)).expect("list resources");
    assert!(
        files.is_empty(),
        "iceoryx2 resources left behind: {files:#?}"
    );
}

pub(crate) fn train_and_swarm(tag: &str, extra: &[&str]) {
    let s = Scratch::new(tag);
    let run_id = unique(tag);
    let engine_out = s.join("engine").display().to_string();
    let swarm_out = s.join("swarm").display().to_string();
    let mut a = vec!["train", "--out", &engine_out];
    a.extend_from_slice(extra);
    run("coordinator", &a).ok();
    let mut b = vec!["swarm", "--out", &swarm_out, "--run-id", &run_id];
    b.extend_from_slice(extra);
    let r = run("coordinator", &b).ok();
    let engine = std::fs::read_to_string(s.join("engine/curve.csv")).expect("engine curve");
    let swarm = std::fs::read_to_string(s.join("swarm/curve.csv")).expect("swarm curve");
    assert_eq!(
        engine,
        swarm,
        "the swarm must compute the engine's curve exactly\n{}",
        r.stdout()
    );
    // Same learned parameters too.
    let pe =
        shared::policy_file::PolicyFile::load(&s.join("engine/policy.bin")).expect("engine policy");
    let ps =
        shared::policy_file::PolicyFile::load(&s.join("swarm/policy.bin")).expect("swarm policy");
    assert_eq!(pe.params, ps.params, "learned parameters differ");
    assert_nothing_left(&run_id);
}

#[test]
fn pooled_swarm_equals_the_engine_byte_for_byte() {
    train_and_swarm(
        "pooled",
        &[
            "--modules",
            "4",
            "--episodes",
            "25",
            "--seed",
            "7",
            "--steps",
            "20",
        ],
    );
}

#[test]
fn independent_swarm_equals_the_engine_byte_for_byte() {
    train_and_swarm(
        "indep",
        &[
            "--modules",
            "3",
            "--episodes",
            "12",
            "--seed",
            "9",
            "--steps",
            "15",
            "--learning",
            "independent",
        ],
    );
}

#[test]
fn llgaps_swarm_equals_the_engine() {
    train_and_swarm(
        "llgaps",
        &[
            "--modules",
            "3",
            "--episodes",
            "8",
            "--seed",
            "4",
            "--steps",
            "10",
            "--algorithm",
            "llgaps",
        ],
    );
}

#[test]
fn a_killed_agent_stops_the_run_cleanly() {
    let s = Scratch::new("kill");
    let run_id = unique("kill");
    let out = s.join("out").display().to_string();
    let child = start(&[
        "swarm",
        "--modules",
        "4",
        "--episodes",
        "100000",
        "--steps",
        "20",
        "--out",
        &out,
        "--run-id",
        &run_id,
        "--on-agent-failure",
        "abort",
    ]);
    // Wait until the agents run, then kill one with SIGKILL.
    let victim = pid_of(&run_id, "--module 2");
    std::thread::sleep(std::time::Duration::from_millis(300));
    signal(&victim, "-9");
    let out = child.wait_with_output().expect("coordinator ends");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success(),
        "the run must fail when an agent dies: {stderr}"
    );
    assert!(
        stderr.contains("agent-2") || stderr.contains("agent 2"),
        "the error names the agent: {stderr}"
    );
    assert_nothing_left(&run_id);
}

/// The mean and the (sample) standard deviation of `v`.
fn mean_sd(v: &[f64]) -> (f64, f64) {
    let n = v.len() as f64;
    let mean = v.iter().sum::<f64>() / n;
    let var = v.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / (n - 1.0).max(1.0);
    (mean, var.sqrt())
}

#[test]
fn the_asynchronous_swarm_learns_and_accounts_for_every_request() {
    let s = Scratch::new("async");
    let run_id = unique("async");
    let out = s.join("out").display().to_string();
    // The coordinator itself fails the run if any episode's accounting is off (requests
    // answered != n x T, or moves applied != moves the agents were told of).
    run(
        "coordinator",
        &[
            "swarm",
            "--execution",
            "async",
            "--modules",
            "4",
            "--steps",
            "20",
            "--episodes",
            "400",
            "--alpha",
            "0.1",
            "--beta",
            "1",
            "--seed",
            "3",
            "--out",
            &out,
            "--run-id",
            &run_id,
        ],
    )
    .ok();
    let text = std::fs::read_to_string(s.join("out/curve.csv")).expect("curve");
    let rewards: Vec<f64> = text
        .lines()
        .skip(1)
        .map(|l| {
            l.split(',')
                .nth(2)
                .expect("reward")
                .parse()
                .expect("number")
        })
        .collect();
    assert_eq!(rewards.len(), 400);
    // How much an asynchronous swarm learns in 400 episodes depends on the timing: each
    // agent acts on its own 1 ms clock, so the order of the modules' moves (and the
    // lattice each observation sees) comes from the scheduler, and under load from the
    // other processes on the machine; the same seed then learns along another path, may
    // settle on a lower plateau, or learn much within its first 100 episodes (a CI run:
    // first 100 at 1.50, last 100 at 2.30, a rise of only 3.3 standard errors). So the test
    // asks what does not depend on the path: that the last 100 episodes walk East far
    // beyond the noise of their mean (over 4 standard errors above 0). A swarm that does
    // not learn keeps the uniform policy, under which East and West are alike and the
    // expected reward is 0 (the random-policy baseline of python/examples: -0.02 cells).
    // (The earlier runs: docs/RELIABILITY.md, "The asynchronous swarm's learning test".)
    let (first, sd_first) = mean_sd(&rewards[..100]);
    let (last, sd_last) = mean_sd(&rewards[300..]);
    let z = last / (sd_last / 10.0).max(1e-9);
    eprintln!("asynchronous swarm: first 100 {first:.3} (sd {sd_first:.3}), last 100 {last:.3} (sd {sd_last:.3}) = {z:.1} standard errors above 0");
    assert!(
        z > 4.0,
        "asynchronous swarm did not learn: first {first:.3}, last {last:.3} = {z:.1} standard errors above 0 (sd {sd_first:.3} and {sd_last:.3})"
    );
    assert_nothing_left(&run_id);
}

#[test]
fn many_agents_with_no_delay_keep_the_robot_connected() {
    // A stress test: 20 agents hammering the world-server asynchronously, no delay. The
    // world-server fails the run if an episode ends with the robot not face-connected, and
    // the coordinator if the accounting of requests and moves is off.
    let s = Scratch::new("stress");
    let run_id = unique("stress");
    let out = s.join("out").display().to_string();
    run(
        "coordinator",
        &[
            "swarm",
            "--execution",
            "async",
            "--modules",
            "20",
            "--steps",
            "30",
            "--episodes",
            "10",
            "--out",
            &out,
            "--run-id",
            &run_id,
        ],
    )
    .ok();
    let text = std::fs::read_to_string(s.join("out/curve.csv")).expect("curve");
    assert_eq!(text.lines().count(), 11);
    assert_nothing_left(&run_id);
}

#[test]
fn the_seeds_asynchronous_policy_runs_in_the_swarm_like_in_the_engine() {
    // Von Neumann observations, the 11 actions and the 220 features; synchronous
    // execution so that the swarm must reproduce the engine exactly.
    train_and_swarm(
        "v220",
        &[
            "--modules",
            "4",
            "--episodes",
            "10",
            "--seed",
            "5",
            "--steps",
            "15",
            "--algorithm",
            "llgaps",
            "--observation",
            "vonneumann",
            "--actions",
            "async11",
            "--features",
            "vonneumann-220",
        ],
    );
}

/// An agent that hangs (SIGSTOP) while it owes nothing in particular (asynchronous
/// episode, the others still acting) is found by the coordinator's heartbeats within
/// about the agent timeout, and `abort` stops the run cleanly.
#[test]
fn a_stopped_agent_is_found_by_heartbeats() {
    let s = Scratch::new("heartbeat");
    let run_id = unique("heartbeat");
    let base = s.join("base");
    let b = base.display().to_string();
    run(
        "coordinator",
        &[
            "train",
            "--execution",
            "async",
            "--modules",
            "4",
            "--episodes",
            "3",
            "--steps",
            "40",
            "--out",
            &b,
        ],
    )
    .ok();
    // 100 ms between a module's actions: an episode lasts about 4 s.
    let toml = std::fs::read_to_string(base.join("run.toml")).expect("run.toml");
    assert!(toml.contains("period = 1.0"), "{toml}");
    let cfg = s.join("slow.toml");
    std::fs::write(&cfg, toml.replace("period = 1.0", "period = 100.0")).expect("write");
    let out = s.join("out").display().to_string();
    let cfg = cfg.display().to_string();
    let child = start(&[
        "swarm",
        "--config",
        &cfg,
        "--out",
        &out,
        "--run-id",
        &run_id,
        "--on-agent-failure",
        "abort",
        "--agent-timeout-ms",
        "1000",
    ]);
    // Wait until agent 2 runs, then stop it a little into the first episode.
    let pid = pid_of(&run_id, "--module 2");
    std::thread::sleep(std::time::Duration::from_millis(800));
    let stopped = std::time::Instant::now();
    signal(&pid, "-STOP");
    let r = child.wait_with_output().expect("wait");
    let took = stopped.elapsed();
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(!r.status.success(), "abort must fail the run\n{err}");
    assert!(
        err.contains("agent 2 failed (no answer to") && err.contains("abort"),
        "{err}"
    );
    eprintln!("stopped agent found and the run stopped {took:?} after SIGSTOP");
    assert_nothing_left(&run_id);
}

/// A run with an inert module (its agent crashed, `--on-agent-failure inert`) still
/// checkpoints; stopped after the crash and resumed, the module stays inert and the
/// curve equals the uninterrupted run's.
#[test]
fn checkpoints_keep_an_inert_module_inert_across_a_resume() {
    let s = Scratch::new("inert-resume");
    let args = |out: &str, run_id: &str| -> Vec<String> {
        [
            "swarm",
            "--modules",
            "4",
            "--episodes",
            "40",
            "--steps",
            "20",
            "--seed",
            "9",
            "--checkpoint-every",
            "10",
            "--on-agent-failure",
            "inert",
            "--agent-misbehave",
            "1=crash-at:15",
            "--out",
            out,
            "--run-id",
            run_id,
        ]
        .iter()
        .map(|a| a.to_string())
        .collect()
    };
    let whole = s.join("whole").display().to_string();
    let id1 = unique("inert-whole");
    let a = args(&whole, &id1);
    run(
        "coordinator",
        &a.iter().map(String::as_str).collect::<Vec<_>>(),
    )
    .ok();
    let want = std::fs::read_to_string(s.join("whole/curve.csv")).expect("curve");
    assert!(want.contains(",agent-1-died;inert\n"), "{want}");
    let cut = s.join("cut").display().to_string();
    let id2 = unique("inert-cut");
    let mut b = args(&cut, &id2);
    b.extend(["--stop-after".to_string(), "25".to_string()]);
    run(
        "coordinator",
        &b.iter().map(String::as_str).collect::<Vec<_>>(),
    )
    .ok();
    let ck = learning::checkpoint::Checkpoint::load(&s.join("cut/checkpoint.bin"))
        .expect("a checkpoint while module 1 is inert");
    assert_eq!((ck.episodes_done, ck.inert.clone()), (25, vec![1]));
    run(
        "coordinator",
        &["swarm", "--resume", &cut, "--run-id", &id2],
    )
    .ok();
    let got = std::fs::read_to_string(s.join("cut/curve.csv")).expect("curve");
    assert_eq!(got, want, "resumed with module 1 inert = uninterrupted");
    assert_nothing_left(&id1);
    assert_nothing_left(&id2);
}

/// Independent learners, `restart`: agent 1 crashes at episode 15; a new process takes
/// module 1 over from the last checkpoint (episode 10: its own table and stream). The
/// run completes, the episode is marked, the whole run repeats exactly (the crash and the
/// checkpoint are at fixed episodes), and it differs from a run without a checkpoint
/// before the crash (whose new agent starts from the initial table).
#[test]
fn an_independent_learner_is_restarted_from_its_checkpoint_reproducibly() {
    let s = Scratch::new("indep-restart");
    let go = |name: &str, every: &str| -> String {
        let out = s.join(name).display().to_string();
        let run_id = unique(name);
        run(
            "coordinator",
            &[
                "swarm",
                "--learning",
                "independent",
                "--modules",
                "4",
                "--episodes",
                "40",
                "--steps",
                "20",
                "--seed",
                "6",
                "--checkpoint-every",
                every,
                "--on-agent-failure",
                "restart",
                "--agent-misbehave",
                "1=crash-at:15",
                "--out",
                &out,
                "--run-id",
                &run_id,
            ],
        )
        .ok();
        assert_nothing_left(&run_id);
        std::fs::read_to_string(s.join(name).join("curve.csv")).expect("curve")
    };
    let a = go("a", "10");
    let marked: Vec<&str> = a.lines().filter(|l| !l.ends_with(',')).collect();
    assert_eq!(marked.len(), 2, "{a}"); // the header and episode 15
    assert!(
        marked[1].starts_with("15,") && marked[1].ends_with(",agent-1-died;agent-1-restarted"),
        "{a}"
    );
    assert_eq!(a.lines().count(), 41);
    assert_eq!(go("b", "10"), a, "the run with a restart repeats exactly");
    // The final checkpoint counts the restart (a resumed run goes on with the budget left).
    let ck = learning::checkpoint::Checkpoint::load(&s.join("a/checkpoint.bin"))
        .expect("the final checkpoint");
    assert_eq!(ck.restarts, vec![0, 1, 0, 0]);
    // Without a checkpoint before the crash the new agent starts from the initial table:
    // the same first 16 episodes, then another curve.
    let c = go("c", "0");
    let head = |t: &str| t.lines().take(17).collect::<Vec<_>>().join("\n");
    assert_eq!(head(&c), head(&a));
    assert_ne!(
        c, a,
        "restarting from the checkpoint is not restarting from scratch"
    );
    // Module 1 went on learning after its restart.
    let p = shared::policy_file::PolicyFile::load(&s.join("a/policies/module-1.bin"))
        .expect("module 1's policy");
    assert!(p.params.iter().any(|&v| v != 0.0));
}

/// `coordinator watch DIR` draws a running swarm's robot from the world's state
/// broadcast, and leaves when asked; the swarm is not disturbed (it stops cleanly on
/// Ctrl-C afterwards and nothing is left).
#[test]
fn a_running_swarm_can_be_watched_live() {
    let s = Scratch::new("watch");
    let run_id = unique("watch");
    let out = s.join("out");
    let o = out.display().to_string();
    let mut child = start(&[
        "swarm",
        "--modules",
        "4",
        "--episodes",
        "100000",
        "--steps",
        "20",
        "--out",
        &o,
        "--run-id",
        &run_id,
    ]);
    wait_for("the run id", 30, || out.join("run-id").exists());
    // The run id is written before the processes start: `watch` waits for the swarm.
    let w = run("coordinator", &["watch", &o, "--frames", "3", "--plain"]).ok();
    let text = w.stdout();
    let headers: Vec<&str> = text.lines().filter(|l| l.starts_with("episode ")).collect();
    assert_eq!(headers.len(), 3, "{text}");
    assert!(headers.iter().all(|h| h.contains(" 4 modules ")), "{text}");
    assert_eq!(
        text.matches('#').count(),
        12,
        "4 modules in each of 3 frames\n{text}"
    );
    signal(&child.id().to_string(), "-INT");
    let r = child.wait().expect("wait");
    assert!(!r.success(), "an interrupted run exits 1");
    assert_nothing_left(&run_id);
    // Nothing runs there now: watching says so.
    run("coordinator", &["watch", &o, "--wait", "0"])
        .fails()
        .stderr_has("no swarm is running");
}
