//! The swarm over Zenoh (`--transport zenoh`): the coordinator listens on the loopback,
//! two modules are remote and their agents are started by hand from the printed join
//! commands, as a person on another host would. Few tests: each Zenoh session costs
//! start-up time.

use integration_tests::{bin, run, unique, Scratch};
use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc::{channel, Receiver};
use std::time::{Duration, Instant};

/// A coordinator started in the background whose stdout lines arrive on a channel (its
/// stderr goes to a file).
struct Coordinator {
    child: Child,
    lines: Receiver<String>,
    stderr: std::path::PathBuf,
}

impl Coordinator {
    fn start(args: &[&str], stderr: std::path::PathBuf) -> Coordinator {
        let mut cmd = Command::new(bin("coordinator"));
        cmd.args(args);
        Coordinator::start_cmd(cmd, stderr)
    }

    fn start_cmd(mut cmd: Command, stderr: std::path::PathBuf) -> Coordinator {
        let mut child = cmd
            .stdout(Stdio::piped())
            .stderr(std::fs::File::create(&stderr).expect("stderr file"))
            .spawn()
            .expect("start coordinator");
        let out = child.stdout.take().expect("stdout");
        let (tx, lines) = channel();
        std::thread::spawn(move || {
            for l in BufReader::new(out).lines().map_while(Result::ok) {
                if tx.send(l).is_err() {
                    break;
                }
            }
        });
        Coordinator {
            child,
            lines,
            stderr,
        }
    }

    /// The next printed join command (its arguments after `agent`).
    fn join_command(&self, secs: u64) -> Vec<String> {
        let deadline = Instant::now() + Duration::from_secs(secs);
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.lines.recv_timeout(left) {
                Ok(l) => {
                    if let Some(cmd) = l.trim().strip_prefix("agent ") {
                        return cmd.split_whitespace().map(str::to_string).collect();
                    }
                }
                Err(e) => panic!(
                    "no join command printed within {secs} s ({}); stderr:\n{}",
                    match e {
                        std::sync::mpsc::RecvTimeoutError::Disconnected => "the coordinator ended",
                        std::sync::mpsc::RecvTimeoutError::Timeout => "timed out",
                    },
                    self.stderr()
                ),
            }
        }
    }

    fn stderr(&self) -> String {
        std::fs::read_to_string(&self.stderr).unwrap_or_default()
    }

    /// Waits for the coordinator to end; its exit status.
    fn wait(mut self, secs: u64) -> (std::process::ExitStatus, String) {
        let deadline = Instant::now() + Duration::from_secs(secs);
        loop {
            if let Some(st) = self.child.try_wait().expect("try_wait") {
                return (st, self.stderr());
            }
            if Instant::now() > deadline {
                let _ = self.child.kill();
                panic!("the coordinator did not end; stderr:\n{}", self.stderr());
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

fn agent(args: &[String], log: std::path::PathBuf) -> Child {
    Command::new(bin("agent"))
        .args(args)
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(log).expect("agent log"))
        .spawn()
        .expect("start agent")
}

/// The argument after `flag` in `args`.
fn arg<'a>(args: &'a [String], flag: &str) -> &'a str {
    let i = args.iter().position(|a| a == flag).expect(flag);
    &args[i + 1]
}

/// A synchronous swarm over Zenoh whose modules 2 and 3 join by hand writes the engine's
/// curve.csv byte for byte. Before they do, a join with a wrong token and one for another
/// run are refused, in words on both sides.
#[test]
fn a_zenoh_swarm_with_two_remote_modules_equals_the_engine() {
    let s = Scratch::new("zenoh-remote");
    let run_id = unique("zremote");
    let extra = [
        "--modules",
        "4",
        "--episodes",
        "12",
        "--seed",
        "7",
        "--steps",
        "15",
    ];
    let engine_out = s.join("engine").display().to_string();
    let swarm_out = s.join("swarm").display().to_string();
    run(
        "coordinator",
        &[&["train", "--out", &engine_out][..], &extra].concat(),
    )
    .ok();
    let c = Coordinator::start(
        &[
            &[
                "swarm",
                "--transport",
                "zenoh",
                "--remote-modules",
                "2,3",
                "--join-timeout-ms",
                "60000",
                "--out",
                &swarm_out,
                "--run-id",
                &run_id,
            ][..],
            &extra,
        ]
        .concat(),
        s.join("coordinator.err"),
    );
    let first = c.join_command(60);
    let second = c.join_command(10);
    let modules: Vec<&str> = [&first, &second]
        .iter()
        .map(|a| arg(a, "--module"))
        .collect();
    assert_eq!(modules, ["2", "3"]);
    // A wrong token, and the right token for another run.
    let mut wrong = first.clone();
    let t = wrong.iter().position(|a| a == "--token").expect("--token") + 1;
    wrong[t] = "0".repeat(32);
    let r = integration_tests::run_cmd(Command::new(bin("agent")).args(&wrong));
    let r = r.fails().stderr_has("wrong token");
    drop(r);
    let other = [&first[..], &["--run-id".into(), "another-run".into()]].concat();
    integration_tests::run_cmd(Command::new(bin("agent")).args(&other))
        .fails()
        .stderr_has("asked for run another-run");
    let a = agent(&first, s.join("agent-2.err"));
    let b = agent(&second, s.join("agent-3.err"));
    let (st, err) = c.wait(180);
    let mut children = [a, b];
    for ch in &mut children {
        let _ = ch.wait();
    }
    assert!(st.success(), "the swarm failed: {err}");
    assert!(
        err.contains("refused a join") && err.contains("wrong token"),
        "{err}"
    );
    let engine = std::fs::read_to_string(s.join("engine/curve.csv")).expect("engine curve");
    let swarm = std::fs::read_to_string(s.join("swarm/curve.csv")).expect("swarm curve");
    assert_eq!(
        engine, swarm,
        "the zenoh swarm must compute the engine's curve"
    );
}

/// A remote agent killed mid-run is a failed agent; with `--on-agent-failure restart` the
/// coordinator prints its join command again, a new agent joins and the run ends well.
#[test]
fn a_killed_remote_agent_rejoins() {
    let s = Scratch::new("zenoh-rejoin");
    let run_id = unique("zrejoin");
    let out = s.join("swarm").display().to_string();
    let c = Coordinator::start(
        &[
            "swarm",
            "--transport",
            "zenoh",
            "--remote-modules",
            "1",
            "--modules",
            "3",
            "--episodes",
            "3000",
            "--steps",
            "20",
            "--seed",
            "5",
            "--on-agent-failure",
            "restart",
            "--out",
            &out,
            "--run-id",
            &run_id,
        ],
        s.join("coordinator.err"),
    );
    let first = c.join_command(60);
    let mut a = agent(&first, s.join("agent-1.err"));
    // Killed once it has joined and the episodes run.
    let t0 = Instant::now();
    while !c.stderr().contains("module 1 joined") {
        assert!(t0.elapsed() < Duration::from_secs(30), "{}", c.stderr());
        std::thread::sleep(Duration::from_millis(20));
    }
    // As soon as an episode has ended: planned rounds run 400 episodes of 3 modules in
    // well under a second here, so a kill after a fixed pause came after the run's end
    // (the coordinator had exited and printed no second join command).
    let rows = || {
        std::fs::read_to_string(s.join("swarm/curve.csv"))
            .map(|t| t.lines().count())
            .unwrap_or(0)
    };
    while rows() < 2 {
        assert!(t0.elapsed() < Duration::from_secs(60), "{}", c.stderr());
        std::thread::sleep(Duration::from_millis(5));
    }
    a.kill().expect("kill the remote agent");
    let _ = a.wait();
    let again = c.join_command(60);
    assert_eq!(arg(&again, "--module"), "1");
    assert_eq!(arg(&again, "--token"), arg(&first, "--token"));
    let mut b = agent(&again, s.join("agent-1b.err"));
    let (st, err) = c.wait(240);
    let _ = b.wait();
    assert!(st.success(), "the run failed: {err}");
    assert!(err.contains("agent 1 failed"), "{err}");
    let curve = std::fs::read_to_string(s.join("swarm/curve.csv")).expect("curve");
    assert!(curve.contains("agent-1-restarted"), "{curve}");
    assert_eq!(curve.lines().count(), 3001, "every episode ran");
}

/// Two network namespaces joined by a veth pair: two hosts on one machine.
struct TwoHosts {
    names: [String; 2],
}

impl TwoHosts {
    /// `None` (and why) where namespaces cannot be made (not root, no `ip`).
    fn new(tag: &str) -> Result<TwoHosts, String> {
        let id = std::process::id() % 100_000;
        let names = [format!("srmr-{tag}-a{id}"), format!("srmr-{tag}-b{id}")];
        let sh = |cmd: &str| -> Result<(), String> {
            let out = Command::new("sh")
                .args(["-c", cmd])
                .output()
                .map_err(|e| format!("{cmd}: {e}"))?;
            if out.status.success() {
                Ok(())
            } else {
                Err(format!(
                    "{cmd}: {}",
                    String::from_utf8_lossy(&out.stderr).trim()
                ))
            }
        };
        let [a, b] = &names;
        sh(&format!("ip netns add {a}"))?;
        let hosts = TwoHosts {
            names: names.clone(),
        };
        sh(&format!("ip netns add {b}"))?;
        let va = format!("va{id}");
        let vb = format!("vb{id}");
        sh(&format!(
            "ip link add {va} netns {a} type veth peer name {vb} netns {b}"
        ))?;
        sh(&format!("ip -n {a} addr add 10.231.0.1/24 dev {va} && ip -n {a} link set {va} up && ip -n {a} link set lo up"))?;
        sh(&format!("ip -n {b} addr add 10.231.0.2/24 dev {vb} && ip -n {b} link set {vb} up && ip -n {b} link set lo up"))?;
        Ok(hosts)
    }

    /// `program args` run in host `k`'s namespace.
    fn command(&self, k: usize, program: &std::path::Path) -> Command {
        let mut c = Command::new("ip");
        c.args(["netns", "exec", &self.names[k]]).arg(program);
        c
    }
}

impl Drop for TwoHosts {
    fn drop(&mut self) {
        for n in &self.names {
            let _ = Command::new("ip").args(["netns", "del", n]).status();
        }
    }
}

/// The coordinator, the world-server and two agents on one host (a network namespace),
/// two remote agents on the other, over a veth pair: the engine's curve. Skipped, saying
/// so, where network namespaces cannot be made.
#[test]
fn two_hosts_in_network_namespaces_equal_the_engine() {
    let hosts = match TwoHosts::new("z") {
        Ok(h) => h,
        Err(why) => {
            eprintln!("SKIPPED two_hosts_in_network_namespaces_equal_the_engine: cannot make network namespaces ({why}); run as root with iproute2");
            return;
        }
    };
    let s = Scratch::new("zenoh-netns");
    let run_id = unique("znetns");
    let extra = [
        "--modules",
        "4",
        "--episodes",
        "10",
        "--seed",
        "3",
        "--steps",
        "12",
    ];
    let engine_out = s.join("engine").display().to_string();
    let swarm_out = s.join("swarm").display().to_string();
    run(
        "coordinator",
        &[&["train", "--out", &engine_out][..], &extra].concat(),
    )
    .ok();
    let mut cmd = hosts.command(0, &bin("coordinator"));
    cmd.args([
        "swarm",
        "--transport",
        "zenoh",
        "--listen",
        "tcp/10.231.0.1:7447",
        "--remote-modules",
        "0,3",
        "--join-timeout-ms",
        "60000",
        "--out",
        &swarm_out,
        "--run-id",
        &run_id,
    ])
    .args(extra);
    let c = Coordinator::start_cmd(cmd, s.join("coordinator.err"));
    let joins = [c.join_command(60), c.join_command(10)];
    let mut agents = Vec::new();
    for (k, j) in joins.iter().enumerate() {
        assert_eq!(arg(j, "--join"), "tcp/10.231.0.1:7447");
        let mut a = hosts.command(1, &bin("agent"));
        a.args(j)
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(s.join(&format!("agent-{k}.err"))).expect("log"));
        agents.push(a.spawn().expect("start a remote agent"));
    }
    let (st, err) = c.wait(180);
    for a in &mut agents {
        let _ = a.wait();
    }
    assert!(st.success(), "the two-host swarm failed: {err}");
    let engine = std::fs::read_to_string(s.join("engine/curve.csv")).expect("engine curve");
    let swarm = std::fs::read_to_string(s.join("swarm/curve.csv")).expect("swarm curve");
    assert_eq!(engine, swarm, "two hosts must compute the engine's curve");
}
