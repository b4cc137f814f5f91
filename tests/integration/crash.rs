//! A crash leaves nothing behind and loses nothing: the swarm's processes leave when the
//! coordinator dies, the last of them removes the run's files, the sweep removes a dead
//! run's files and never a live one's, run directories are locked and never silently
//! overwritten, a `train` killed at random moments always resumes to the uninterrupted
//! run, and the launch script works from anywhere. Bounds are generous (a loaded 2-core
//! machine); the measured figures are printed and recorded in docs/RELIABILITY.md.

use crate::swarm::{assert_nothing_left, processes_with};
use integration_tests::{bin_dir, fixture, repo_root, run, run_cmd, start, unique, wait_for};
use integration_tests::{signal, Scratch};
use shared::transport::SwarmLayout;
use std::path::{Path, PathBuf};
use std::process::{Child, Command};
use std::time::{Duration, Instant};
use transport_ipc as ipc;

fn files_of(run_id: &str) -> Vec<PathBuf> {
    ipc::run_resources(&SwarmLayout::new(run_id, 1, 1)).expect("list the run's files")
}

fn s(p: &Path) -> String {
    p.display().to_string()
}

/// Starts a swarm of `modules` agents into `dir` that runs until it is stopped (a
/// checkpoint every 5 episodes); `extra`: more options.
fn start_swarm(modules: &str, dir: &Path, extra: &[&str]) -> Child {
    let d = s(dir);
    let mut args = vec![
        "swarm",
        "--modules",
        modules,
        "--out",
        &d,
        "--episodes",
        "1000000",
        "--steps",
        "20",
        "--seed",
        "2",
        "--checkpoint-every",
        "5",
    ];
    args.extend_from_slice(extra);
    start(&args)
}

/// Waits until the swarm of `modules` agents started into `dir` runs: its run id written
/// (the coordinator's default is owner-stamped), its world-server and agents up, its first
/// checkpoint written (every endpoint open, episodes under way). Returns its run id.
fn until_running(dir: &Path, modules: usize) -> String {
    let p = dir.join("run-id");
    let mut id = String::new();
    wait_for("the run-id file", 60, || {
        id = std::fs::read_to_string(&p).unwrap_or_default();
        id.ends_with('\n')
    });
    let id = id.trim().to_string();
    wait_for("the swarm's processes", 60, || {
        processes_with(&id).len() > modules
    });
    wait_for("a checkpoint", 60, || dir.join("checkpoint.bin").exists());
    id
}

#[test]
fn orphans_leave_at_once_and_nothing_is_left_after_the_coordinators_sigkill() {
    let sc = Scratch::new("crash-k9");
    let out = sc.join("out");
    let mut child = start_swarm("6", &out, &[]);
    let run_id = until_running(&out, 6);
    assert!(!files_of(&run_id).is_empty());
    let t0 = Instant::now();
    child.kill().expect("SIGKILL the coordinator");
    child.wait().expect("reap the coordinator");
    let (mut procs_gone, mut files_gone) = (None, None);
    while t0.elapsed() < Duration::from_secs(20) && files_gone.is_none() {
        if procs_gone.is_none() && processes_with(&run_id).is_empty() {
            procs_gone = Some(t0.elapsed());
        }
        if procs_gone.is_some() && files_of(&run_id).is_empty() {
            files_gone = Some(t0.elapsed());
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    eprintln!(
        "coordinator SIGKILLed: processes gone after {procs_gone:?}, files after {files_gone:?}"
    );
    let procs = procs_gone.unwrap_or_else(|| panic!("left: {:#?}", processes_with(&run_id)));
    let files = files_gone.unwrap_or_else(|| panic!("left: {:#?}", files_of(&run_id)));
    assert!(
        procs < Duration::from_secs(10),
        "processes left for {procs:?}"
    );
    assert!(files < Duration::from_secs(10), "files left for {files:?}");
    // They left because of the parent-death signal (caught), not the parent-pid guard.
    let logs = std::fs::read_dir(out.join("logs")).expect("logs");
    let caught = logs
        .flatten()
        .filter(|e| {
            std::fs::read_to_string(e.path())
                .unwrap_or_default()
                .contains("termination requested")
        })
        .count();
    assert!(
        caught >= 1,
        "no process says it caught the termination signal"
    );
    assert_nothing_left(&run_id);
    // The run's lock is stale now; the run resumes (and is stopped again) from its
    // checkpoint.
    let done = learning::checkpoint::Checkpoint::load(&out.join("checkpoint.bin"))
        .expect("checkpoint")
        .episodes_done;
    let stop = (done + 3).to_string();
    let r = run(
        "coordinator",
        &["swarm", "--resume", &s(&out), "--stop-after", &stop],
    )
    .ok();
    assert!(
        r.stderr().contains("took over the stale lock"),
        "{}",
        r.report()
    );
    assert!(!out.join("run.lock").exists());
}

#[test]
fn a_sweep_beside_two_live_swarms_removes_a_dead_runs_files_and_nothing_of_theirs() {
    let sc = Scratch::new("crash-sweep");
    let (a, b, dead) = (sc.join("a"), sc.join("b"), sc.join("dead"));
    // Two live swarms: one with the coordinator's own (owner-stamped) run id, one with a
    // run id given by hand (no owner in it: kept because its nodes are alive).
    let given = unique("crash-sweep-b");
    let mut live_a = start_swarm("3", &a, &[]);
    let mut live_b = start_swarm("3", &b, &["--run-id", &given]);
    // A run killed outright, every process at once (all stopped first, so none can
    // react: no restart, no clean-up): only a sweep can clean it.
    let mut victim = start_swarm("3", &dead, &[]);
    let id_a = until_running(&a, 3);
    assert_eq!(until_running(&b, 3), given);
    let id_dead = until_running(&dead, 3);
    let pids: Vec<String> = std::iter::once(victim.id().to_string())
        .chain(
            processes_with(&id_dead)
                .iter()
                .map(|p| p.split(':').next().unwrap_or_default().to_string()),
        )
        .collect();
    for p in &pids {
        signal(p, "-STOP");
    }
    for p in &pids {
        signal(p, "-9");
    }
    victim.wait().expect("reap");
    wait_for("the dead run's processes to be reaped", 20, || {
        processes_with(&id_dead).is_empty()
    });
    let before_a = files_of(&id_a);
    let before_b = files_of(&given);
    assert!(!before_a.is_empty() && !before_b.is_empty());
    let prefix_dead = ipc::run_prefix(&id_dead);
    // (Any coordinator started meanwhile by a test beside this one sweeps too: the dead
    // run's files may go before the dry run looks.)
    let dry = run("coordinator", &["clean", "--dry-run"]).ok();
    if !files_of(&id_dead).is_empty() {
        for line in dry.stdout().lines().filter(|l| l.contains(&prefix_dead)) {
            eprintln!("dry run: {line}");
            assert!(line.starts_with("would remove"), "{}", dry.report());
        }
    }
    for (id, tag) in [(&id_a, "a"), (&given, "b")] {
        let line = dry
            .stdout()
            .lines()
            .find(|l| l.contains(&ipc::run_prefix(id)))
            .map(str::to_string)
            .unwrap_or_default();
        assert!(line.starts_with("kept"), "swarm {tag}: {}", dry.report());
    }
    // Any coordinator start sweeps (and logs what it removed).
    let t0 = Instant::now();
    let started = run(
        "coordinator",
        &[
            "train",
            "--modules",
            "2",
            "--episodes",
            "1",
            "--out",
            &s(&sc.join("t")),
        ],
    )
    .ok();
    wait_for("the dead run's files to go", 10, || {
        files_of(&id_dead).is_empty()
    });
    eprintln!(
        "dead run's files gone {:?} after a coordinator start",
        t0.elapsed()
    );
    if started.stderr().contains(&prefix_dead) {
        eprintln!(
            "swept at the start of `coordinator train`: {}",
            started.stderr().trim()
        );
        assert!(started.stderr().contains("removed"), "{}", started.report());
    }
    let cleaned = run("coordinator", &["clean"]).ok();
    for (id, before) in [(&id_a, &before_a), (&given, &before_b)] {
        let after = files_of(id);
        let lost: Vec<&PathBuf> = before.iter().filter(|p| !after.contains(p)).collect();
        assert!(
            lost.is_empty(),
            "a live run lost {lost:#?}\n{}",
            cleaned.report()
        );
    }
    // Both swarms still work: a clean stop needs every process (the checkpoint collects
    // the policies from the agents over shared memory).
    for (child, id) in [(&mut live_a, &id_a), (&mut live_b, &given)] {
        signal(&child.id().to_string(), "-INT");
        let st = child.wait().expect("wait");
        assert_eq!(st.code(), Some(1), "interrupted run's status");
        assert_nothing_left(id);
    }
    for d in [&a, &b] {
        let ck = learning::checkpoint::Checkpoint::load(&d.join("checkpoint.bin"))
            .expect("checkpoint written at the stop");
        assert!(ck.episodes_done > 0);
    }
}

#[test]
fn a_run_directory_holds_one_run_and_is_never_silently_overwritten() {
    let sc = Scratch::new("crash-lock");
    let d = sc.join("run");
    let ds = s(&d);
    let long = [
        "train",
        "--modules",
        "4",
        "--episodes",
        "10000000",
        "--out",
        &ds,
    ];
    let mut first = start(&long);
    wait_for("the first run's run.toml", 30, || {
        d.join("run.toml").exists()
    });
    // A second run in the same directory, started while the first runs: refused.
    for args in [
        &["train", "--modules", "4", "--episodes", "10", "--out", &ds][..],
        &["swarm", "--modules", "2", "--episodes", "10", "--out", &ds][..],
        &["train", "--resume", &ds][..],
    ] {
        run("coordinator", args)
            .fails()
            .stderr_has("is in use by another run")
            .stderr_has(&format!("pid {}", first.id()));
    }
    first.kill().expect("SIGKILL");
    first.wait().expect("reap");
    // A fresh run refuses the directory of the killed run, naming it (and takes the stale
    // lock of the dead process over, to look).
    run(
        "coordinator",
        &["train", "--modules", "4", "--episodes", "10", "--out", &ds],
    )
    .fails()
    .stderr_has("already holds a run")
    .stderr_has("--force")
    .stderr_has("took over the stale lock");
    // --force replaces it.
    run(
        "coordinator",
        &[
            "train",
            "--modules",
            "4",
            "--episodes",
            "30",
            "--out",
            &ds,
            "--force",
        ],
    )
    .ok()
    .stderr_has("--force: removed the run");
    let curve = std::fs::read_to_string(d.join("curve.csv")).expect("curve");
    assert_eq!(curve.lines().count(), 31);
    // A finished run is refused as well, and --force and --resume do not go together.
    run("coordinator", &["swarm", "--modules", "2", "--out", &ds])
        .fails()
        .stderr_has("curve.csv has 30 episodes");
    run("coordinator", &["train", "--resume", &ds, "--force"]).fails();
    assert!(!d.join("run.lock").exists());
}

#[test]
fn two_swarms_into_one_directory_the_second_is_refused() {
    let sc = Scratch::new("crash-2sw");
    let d = sc.join("run");
    let mut first = start_swarm("2", &d, &[]);
    let id = until_running(&d, 2);
    run("coordinator", &["swarm", "--modules", "2", "--out", &s(&d)])
        .fails()
        .stderr_has("is in use by another run");
    signal(&first.id().to_string(), "-INT");
    assert_eq!(first.wait().expect("wait").code(), Some(1));
    assert_nothing_left(&id);
}

#[test]
fn an_experiment_refuses_an_out_holding_one_unless_forced() {
    let sc = Scratch::new("crash-exp");
    let out = s(&sc.join("exp"));
    let args = [
        "experiment",
        "fig2a",
        "--runs",
        "1",
        "--episodes",
        "20",
        "--jobs",
        "1",
        "--out",
        &out,
    ];
    run("coordinator", &args).ok();
    run("coordinator", &args)
        .fails()
        .stderr_has("already holds an experiment's outputs");
    run("coordinator", &[&args[..], &["--replot"]].concat()).ok();
    run("coordinator", &[&args[..], &["--force"]].concat()).ok();
}

/// A tiny generator for the kill moments (deterministic test, no clock seeds).
fn lcg(state: &mut u64) -> u64 {
    *state = state
        .wrapping_mul(6_364_136_223_846_793_005)
        .wrapping_add(1_442_695_040_888_963_407);
    *state >> 33
}

#[test]
fn train_killed_at_random_moments_always_resumes_to_the_uninterrupted_run() {
    let sc = Scratch::new("crash-rand");
    // Checkpoints every 5 episodes, each written (no interval between two writes): most
    // of the run's time is spent writing them, so kills land inside writes as well as
    // between them.
    let run_args = [
        "--modules",
        "4",
        "--episodes",
        "1500",
        "--steps",
        "20",
        "--seed",
        "11",
        "--checkpoint-every",
        "5",
        "--checkpoint-min-interval-ms",
        "0",
    ];
    let whole = sc.join("whole");
    let t0 = Instant::now();
    run(
        "coordinator",
        &[&["train", "--out", &s(&whole)][..], &run_args].concat(),
    )
    .ok();
    let span = t0.elapsed().as_millis() as u64;
    let want_curve = std::fs::read(whole.join("curve.csv")).expect("curve");
    let want_policy = std::fs::read(whole.join("policy.bin")).expect("policy");
    let mut rng = 0x5eed_u64;
    let (mut mid, mut tmp_left) = (0, 0);
    for k in 0..6 {
        let cut = sc.join(&format!("cut-{k}"));
        let mut child = start(&[&["train", "--out", &s(&cut)][..], &run_args].concat());
        wait_for("run.toml", 30, || cut.join("run.toml").exists());
        std::thread::sleep(Duration::from_millis(lcg(&mut rng) % span.max(1)));
        child.kill().expect("SIGKILL");
        let finished = child.wait().expect("reap").success();
        let ck = learning::checkpoint::Checkpoint::load(&cut.join("checkpoint.bin"));
        let done = ck.as_ref().map_or(0, |c| c.episodes_done);
        if !finished && done < 1500 {
            mid += 1;
        }
        if std::fs::read_dir(&cut)
            .expect("dir")
            .flatten()
            .any(|e| e.file_name().to_string_lossy().contains(".tmp."))
        {
            tmp_left += 1;
        }
        let r = run("coordinator", &["train", "--resume", &s(&cut)]).ok();
        assert_eq!(
            std::fs::read(cut.join("curve.csv")).expect("curve"),
            want_curve,
            "try {k}: killed after {done} episodes\n{}",
            r.report()
        );
        assert_eq!(
            std::fs::read(cut.join("policy.bin")).expect("policy"),
            want_policy
        );
        assert!(
            !std::fs::read_dir(&cut)
                .expect("dir")
                .flatten()
                .any(|e| e.file_name().to_string_lossy().contains(".tmp.")),
            "a temporary file survived the resume"
        );
    }
    eprintln!("random kills: 6 tries, {mid} mid-run, {tmp_left} left a temporary file; every resume equal");
}

#[test]
fn the_launch_script_honours_cargo_target_dir_and_the_callers_directory() {
    let sc = Scratch::new("crash-launch");
    let target = bin_dir()
        .parent()
        .expect("target/<profile> has a parent")
        .to_path_buf();
    std::fs::copy(fixture("rect3x2.txt"), sc.join("robot.txt")).expect("copy the lattice");
    let script = repo_root().join("scripts/launch-swarm.sh");
    // The script builds the binaries into `target`: as this suite's binaries were built
    // (with Zenoh: .ci/run's `--workspace --all-targets --features zenoh`; without: the
    // README's `cargo build --release`), so that it finds them up to date. Built any
    // other way, it would recompile and replace them under the tests still running
    // (the Zenoh tests failed without Zenoh; the asynchronous ones, starved of CPU by
    // the rebuild, timed out).
    let zenoh = if cfg!(feature = "zenoh") { "1" } else { "0" };
    let mut cmd = Command::new(&script);
    cmd.current_dir(&sc.path)
        .env("CARGO_TARGET_DIR", &target)
        .env("SRMR_ZENOH", zenoh)
        .env("SRMR_ALL_TARGETS", zenoh)
        .args([
            "--lattice",
            "robot.txt",
            "--episodes",
            "3",
            "--steps",
            "5",
            "--out",
            "rel/out",
        ]);
    run_cmd(&mut cmd).ok();
    assert!(
        sc.join("rel/out/curve.csv").exists(),
        "--out taken from the caller's directory"
    );
    let toml = std::fs::read_to_string(sc.join("rel/out/run.toml")).expect("run.toml");
    assert!(toml.contains("robot.txt"), "{toml}");
    // Relative --config and the default --out, from the caller's directory too.
    let mut cmd = Command::new(&script);
    cmd.current_dir(&sc.path)
        .env("CARGO_TARGET_DIR", &target)
        .env("SRMR_ZENOH", zenoh)
        .env("SRMR_ALL_TARGETS", zenoh)
        .args(["--config", "rel/out/run.toml", "--episodes", "2"]);
    run_cmd(&mut cmd).ok();
    assert!(sc.join("runs/swarm/curve.csv").exists());
}

/// The rows `dir`'s curve.csv has now (it is appended as episodes end).
fn rows_now(dir: &Path) -> usize {
    std::fs::read_to_string(dir.join("curve.csv"))
        .map(|t| t.lines().count().saturating_sub(1))
        .unwrap_or(0)
}

/// The pid of run `run_id`'s world-server other than `not` (none yet: empty).
fn world_pid(run_id: &str, not: &str) -> String {
    processes_with(run_id)
        .into_iter()
        .filter(|p| p.contains("world-server"))
        .map(|p| p.split(':').next().unwrap_or_default().to_string())
        .find(|p| p != not)
        .unwrap_or_default()
}

/// Runs `args` with `train` and with `swarm`, `SIGKILL`s the swarm's world-server twice
/// (each time past a checkpoint of that world-server's: the first, or after a restart,
/// episodes beyond where the last one died; the second not before episode `second`), and
/// checks that the coordinator restarted it
/// from the checkpoint each time by itself, that the run ended well, that its `files`
/// equal the engine's, and that nothing of the run is left.
fn world_killed_twice(tag: &str, args: &[&str], files: &[&str], second: usize) {
    let sc = Scratch::new(tag);
    let run_id = unique(tag);
    let (engine, out) = (sc.join("engine"), sc.join("out"));
    run(
        "coordinator",
        &[&["train", "--out", &s(&engine)][..], args].concat(),
    )
    .ok();
    let o = s(&out);
    let child = start(&[&["swarm", "--out", &o, "--run-id", &run_id][..], args].concat());
    let mut killed = String::new();
    for k in 1..=2 {
        let mut world = String::new();
        wait_for("a (new) world-server", 60, || {
            world = world_pid(&run_id, &killed);
            !world.is_empty()
        });
        let past = (rows_now(&out) + 45).max(if k == 2 { second } else { 0 });
        wait_for("episodes under way", 120, || rows_now(&out) >= past);
        signal(&world, "-9");
        eprintln!("{tag}: world-server {world} killed ({k}) at about episode {past}");
        killed = world;
    }
    let res = child.wait_with_output().expect("wait");
    let err = String::from_utf8_lossy(&res.stderr);
    assert!(res.status.success(), "{err}");
    for k in 1..=2 {
        assert!(
            err.contains(&format!("world-server restart {k} of 3")),
            "{err}"
        );
        assert!(out
            .join(format!("logs/world.world-restart-{k}.log"))
            .exists());
    }
    for f in files {
        let (want, got) = (
            std::fs::read_to_string(engine.join(f)).expect("the engine's file"),
            std::fs::read_to_string(out.join(f)).expect("the swarm's file"),
        );
        assert!(want == got, "{f} differs from the uninterrupted run's");
    }
    assert_nothing_left(&run_id);
}

/// The world-server `SIGKILL`ed twice mid-run: each time the coordinator starts the
/// run's processes again from its last checkpoint and goes on by itself (the default,
/// `--world-restarts 3`); the run ends well and its curve.csv equals the uninterrupted
/// run's (the engine's, which a synchronous swarm's equals byte for byte).
#[test]
fn a_killed_world_server_is_restarted_from_the_checkpoint_and_the_curve_is_unchanged() {
    let args = [
        "--modules",
        "4",
        "--episodes",
        "4000",
        "--steps",
        "20",
        "--seed",
        "4",
        "--checkpoint-every",
        "20",
    ];
    world_killed_twice("crw", &args, &["curve.csv"], 0);
}

/// The same in an IGAPS run of independent learners (stages of 2 and 5 modules; the first
/// ends by episode 750), killed once in each stage: the processes started again are those
/// of the stage the checkpoint is in, in its state; curve.csv and stages.csv equal the
/// engine's.
#[test]
fn an_igaps_swarm_whose_world_server_is_killed_goes_on_to_the_same_curve_and_stages() {
    let args = [
        "--algorithm",
        "igaps",
        "--learning",
        "independent",
        "--modules",
        "5",
        "--igaps-sizes",
        "2,5",
        "--episodes",
        "1500",
        "--steps",
        "15",
        "--seed",
        "11",
        "--checkpoint-every",
        "20",
    ];
    world_killed_twice("crwi", &args, &["curve.csv", "stages.csv"], 900);
}
