//! Who runs the swarm's nodes (the world-server and the agents) for the driver: local
//! child processes of the real binaries ([`ProcessNodes`]), threads in the protocol tests,
//! or (later) agents on other machines that join over the network. The driver only
//! starts, watches and stops nodes through [`Nodes`]; it never assumes a node is a local
//! child process.

use super::supervisor::{bin_dir, Event, Supervisor};
use anyhow::{Context, Result};
use shared::cpus::CpuSet;
use shared::transport::Peer;
use std::path::{Path, PathBuf};
use std::time::Duration;

/// Something the driver must hear about its nodes.
#[derive(Debug)]
pub enum NodeEvent {
    /// The node `instance` of `who` ended (`status` says how, for the report).
    Exited {
        who: Peer,
        instance: u64,
        status: String,
    },
    /// The user asked the run to stop (SIGINT or SIGTERM).
    Interrupted,
}

/// What a node is doing, for the report of a stuck run.
#[derive(Clone, Debug)]
pub struct NodeState {
    pub text: String,
    /// Simply asleep waiting for a message (not worth a line in the report).
    pub waiting: bool,
}

/// Starts, watches and stops the nodes of a run.
pub trait Nodes {
    /// Starts a node for `who` (the world-server or agent `i`); `label` tells this start
    /// from the module's earlier ones (`""`, `.restart-1`, `.stage`). Returns the new
    /// node's instance id (its events carry it).
    fn start(&mut self, who: Peer, label: &str) -> Result<u64>;
    /// The next event, if any (never blocks).
    fn next_event(&mut self) -> Option<NodeEvent>;
    /// The instance of `who` started last.
    fn instance(&self, who: Peer) -> Option<u64>;
    /// The process id `who`'s hello must carry, when its node is a local process.
    fn pid(&self, who: Peer) -> Option<u32>;
    /// Stops `who`'s node at once (it stayed silent while it owed a message).
    fn kill(&mut self, who: Peer);
    /// What `who`'s node is doing.
    fn describe(&self, who: Peer) -> NodeState;
    /// What `who`'s node said last before it ended (its log's last line), if anything.
    fn last_words(&self, _who: Peer) -> Option<String> {
        None
    }
    /// Whether the user asked the run to stop, without taking an event (for loops that
    /// must leave the events to [`Nodes::next_event`]'s reader, e.g. the start-up's
    /// spawns).
    fn interrupt_requested(&self) -> bool {
        false
    }
    /// The start-up is over: the nodes `started` (the world-server and the agents, all
    /// registered) move to the run's cores, and the nodes started from now on (IGAPS's
    /// later agents, restarted ones) start there. Until then a placement waits, so that
    /// the processes of a large swarm start on every core the coordinator may use (a
    /// thousand agents started on one core took 1.8 times as long, BENCHMARKS.md).
    fn place(&mut self, _started: &[Peer]) -> Result<()> {
        Ok(())
    }
    /// The run is over: the nodes `living` (and the coordinator) may use every core the
    /// coordinator was started with again, so that a large swarm ends on all of them.
    /// Ending (unmapping their shared memory) takes a thousand agents about 2 s of CPU;
    /// on one core it also starved the coordinator's own sends of `Shutdown`.
    fn release(&mut self, _living: &[Peer]) {}
    /// Waits up to `grace` for every node to end on its own, then stops the rest.
    fn finish(self, grace: Duration)
    where
        Self: Sized;
}

/// How to start the run's binaries.
#[derive(Clone, Debug)]
pub struct Launch {
    /// Where the binaries are.
    pub bins: PathBuf,
    /// Where each process's log goes (`world.log`, `agent-<i><label>.log`).
    pub logs: PathBuf,
    /// The arguments every process of the run takes (run id, agents, configuration).
    pub common: Vec<String>,
    /// The world-server's own arguments.
    pub world: Vec<String>,
    /// Test-only fault injection: (module, fault spec) for the first process of that
    /// module, which is then the tests' faulty peer `fault-agent --fault SPEC` instead
    /// of `agent` (a restarted agent behaves).
    pub faults: Vec<(u32, String)>,
    /// The cores every node runs on once the start-up is over ([`Nodes::place`]; `None`:
    /// wherever the coordinator may); see [`super::placement`].
    pub cores: Option<CpuSet>,
}

impl Launch {
    /// The binaries beside this coordinator (or in `SRMR_BIN_DIR`).
    pub fn here(logs: &Path, common: Vec<String>, world: Vec<String>) -> Result<Launch> {
        Ok(Launch {
            bins: bin_dir()?,
            logs: logs.to_path_buf(),
            common,
            world,
            faults: Vec::new(),
            cores: None,
        })
    }
}

/// The nodes as local child processes of the real binaries.
pub struct ProcessNodes {
    sup: Supervisor,
    launch: Launch,
    /// Modules whose first process was started (fault injection is for that one only).
    started: Vec<u32>,
    /// The label of each node's current log.
    labels: std::collections::HashMap<Peer, String>,
    /// Whether the start-up is over ([`Nodes::place`]): nodes then start on the run's
    /// cores.
    placed: bool,
    /// The cores the coordinator was started with (the start-up's and the end's,
    /// [`Nodes::release`]).
    allowed: Option<CpuSet>,
}

impl ProcessNodes {
    /// Moves the processes of `who` onto `cores`; how many moved. A node gone meanwhile
    /// is no failure here: its exit is the driver's news.
    fn move_nodes(&self, who: &[Peer], cores: &CpuSet) -> usize {
        let mut moved = 0;
        for &w in who {
            let Some(pid) = self.sup.pid(w) else {
                continue;
            };
            match cores.pin_process(pid) {
                Ok(()) => moved += 1,
                Err(e) => {
                    tracing::debug!(who = %w, pid, error = %e, "not moved onto cores {cores}")
                }
            }
        }
        moved
    }
}

/// The test peer that misbehaves as asked (built with the workspace, from `tests/`).
pub const FAULT_AGENT: &str = "fault-agent";

impl ProcessNodes {
    pub fn new(launch: Launch) -> Result<ProcessNodes> {
        std::fs::create_dir_all(&launch.logs)
            .with_context(|| format!("creating {}", launch.logs.display()))?;
        if !launch.faults.is_empty() && !launch.bins.join(FAULT_AGENT).exists() {
            anyhow::bail!(
                "--agent-misbehave needs the test peer `{FAULT_AGENT}` beside the coordinator ({}): build the workspace (`cargo build --workspace --release`)",
                launch.bins.display()
            );
        }
        Ok(ProcessNodes {
            sup: Supervisor::new()?,
            launch,
            started: Vec::new(),
            labels: std::collections::HashMap::new(),
            placed: false,
            allowed: CpuSet::of_this_thread().ok(),
        })
    }

    fn log_path(&self, who: Peer, label: &str) -> PathBuf {
        match who {
            Peer::Agent(i) => self.launch.logs.join(format!("agent-{i}{label}.log")),
            _ => self.launch.logs.join(format!("world{label}.log")),
        }
    }
}

impl Nodes for ProcessNodes {
    fn start(&mut self, who: Peer, label: &str) -> Result<u64> {
        let l = &self.launch;
        let (program, args) = match who {
            Peer::Agent(i) => {
                let mut args = [l.common.clone(), vec!["--module".into(), i.to_string()]].concat();
                let mut program = l.bins.join("agent");
                if !self.started.contains(&i) {
                    self.started.push(i);
                    if let Some((_, spec)) = l.faults.iter().find(|(m, _)| *m == i) {
                        program = l.bins.join(FAULT_AGENT);
                        args.extend(["--fault".to_string(), spec.clone()]);
                    }
                }
                (program, args)
            }
            _ => (
                l.bins.join("world-server"),
                [vec!["serve".to_string()], l.common.clone(), l.world.clone()].concat(),
            ),
        };
        let log = self.log_path(who, label);
        let cores = self.launch.cores.as_ref().filter(|_| self.placed);
        let pid = self.sup.spawn(who, &program, &args, &log, cores)?;
        self.labels.insert(who, label.to_string());
        Ok(u64::from(pid))
    }

    fn next_event(&mut self) -> Option<NodeEvent> {
        let ev = self.sup.events.try_recv().ok()?;
        Some(match ev {
            Event::Interrupted => NodeEvent::Interrupted,
            Event::Exited {
                who, pid, status, ..
            } => NodeEvent::Exited {
                who,
                instance: u64::from(pid),
                status: format!("pid {pid} exited: {status}"),
            },
        })
    }

    fn instance(&self, who: Peer) -> Option<u64> {
        self.sup.pid(who).map(u64::from)
    }

    fn pid(&self, who: Peer) -> Option<u32> {
        self.sup.pid(who)
    }

    fn kill(&mut self, who: Peer) {
        self.sup.signal(who, 9);
    }

    fn describe(&self, who: Peer) -> NodeState {
        let text = self.sup.describe(who);
        NodeState {
            waiting: text.contains("(sleeping)"),
            text,
        }
    }

    fn last_words(&self, who: Peer) -> Option<String> {
        let label = self.labels.get(&who)?;
        let text = std::fs::read_to_string(self.log_path(who, label)).ok()?;
        let line = text.lines().rev().find(|l| !l.trim().is_empty())?;
        Some(line.trim().to_string())
    }

    fn interrupt_requested(&self) -> bool {
        self.sup.interrupt_requested()
    }

    fn place(&mut self, started: &[Peer]) -> Result<()> {
        self.placed = true;
        let Some(cores) = &self.launch.cores else {
            return Ok(());
        };
        // The coordinator's own threads (the supervisor's too) join the nodes: its
        // messages of each episode then wake no other core either.
        cores
            .pin_this_process()
            .with_context(|| format!("moving the coordinator onto cores {cores}"))?;
        let moved = self.move_nodes(started, cores);
        tracing::debug!(moved, %cores, "the started nodes moved onto the run's cores");
        Ok(())
    }

    fn release(&mut self, living: &[Peer]) {
        let (Some(allowed), Some(_), true) = (&self.allowed, &self.launch.cores, self.placed)
        else {
            return;
        };
        if let Err(e) = allowed.pin_this_process() {
            tracing::debug!(error = %e, "the coordinator stays on the run's cores");
        }
        let moved = self.move_nodes(living, allowed);
        tracing::debug!(moved, %allowed, "the nodes may use every core again, to end");
    }

    fn finish(self, grace: Duration) {
        self.sup.finish(grace);
    }
}
