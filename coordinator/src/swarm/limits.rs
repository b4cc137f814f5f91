//! What the machine allows a swarm of N processes on one host, checked (and raised where
//! the coordinator may) before any process starts, so that a size beyond it is refused at
//! once with a sentence naming the limit and the option, not found out by a process that
//! fails half-way through a thousand agents' start-up.
//!
//! The biggest users of each resource are the coordinator and the world-server: each
//! holds, per agent, the agent's inbox services (two), its ports and their connections,
//! and iceoryx2 keeps a descriptor open for every file and shared-memory segment it
//! maps. Measured at 100 agents (docs/results/scale-diagnosis.txt, section 7): the
//! coordinator 14.4 descriptors and 11.6 mappings per agent, the world-server 13.4 and
//! 11.5 (26 descriptors per agent before the inbox's hot and control services became
//! one). The children inherit the coordinator's descriptor limit.

use anyhow::{bail, Result};
use rustix::process::{getrlimit, setrlimit, Resource, Rlimit};

/// Open files the coordinator (and a little fewer the world-server) needs per agent
/// (measured: 1,439 at 100 agents; per agent 4 data segments, 2 service files, 2 port
/// tags, 2 dynamic configs, 2 connections, an event and a process descriptor, each held
/// open).
pub const FILES_PER_AGENT: u64 = 15;
/// Memory mappings the coordinator or the world-server needs per agent (measured: 1,159
/// and 1,151 at 100 agents).
pub const MAPS_PER_AGENT: u64 = 14;
/// Files and mappings besides the agents' (binaries, libraries, logs, the runtime).
const BASE: u64 = 1024;

/// Checks that a swarm of `agents` agent processes fits this machine's limits, raising
/// the descriptor limit (RLIMIT_NOFILE) of this process, which its children inherit, when
/// it may; an error names the limit and what to do.
pub fn check(agents: u32) -> Result<()> {
    let n = u64::from(agents);
    let files = BASE + FILES_PER_AGENT * n;
    raise_open_files(files, agents)?;
    #[cfg(target_os = "linux")]
    if let Some(max) = read_u64("/proc/sys/vm/max_map_count") {
        let maps = BASE + MAPS_PER_AGENT * n;
        if maps > max {
            bail!(
                "{agents} agents need about {maps} memory mappings in the coordinator and in the world-server ({MAPS_PER_AGENT} per agent), but this machine allows {max} (vm.max_map_count): raise it (sysctl -w vm.max_map_count={maps}) or run fewer --modules"
            );
        }
    }
    // (`None`: unlimited)
    if let Some(procs) = getrlimit(Resource::Nproc).current {
        if procs < n + 64 {
            bail!(
                "{agents} agents need {} processes, but this user may run {procs} (ulimit -u, RLIMIT_NPROC): raise it or run fewer --modules",
                n + 2,
            );
        }
    }
    Ok(())
}

fn raise_open_files(files: u64, agents: u32) -> Result<()> {
    // (`None`: unlimited)
    let lim = getrlimit(Resource::Nofile);
    let Some(cur) = lim.current else {
        return Ok(());
    };
    if cur >= files {
        return Ok(());
    }
    let want = Rlimit {
        current: Some(files),
        maximum: lim.maximum.map(|max| max.max(files)),
    };
    // Raising the hard limit needs CAP_SYS_RESOURCE; without it we try the soft limit
    // alone.
    if setrlimit(Resource::Nofile, want).is_ok() {
        tracing::info!(
            from = cur,
            to = files,
            "raised the open-file limit for the swarm"
        );
        return Ok(());
    }
    if lim.maximum.is_none_or(|hard| hard >= files) {
        let soft = Rlimit {
            current: Some(files),
            maximum: lim.maximum,
        };
        // A soft limit up to the hard one needs no privilege.
        if setrlimit(Resource::Nofile, soft).is_ok() {
            return Ok(());
        }
    }
    let hard = lim.maximum.unwrap_or(u64::MAX);
    bail!(
        "{agents} agents need about {files} open files in the coordinator and in the world-server ({FILES_PER_AGENT} per agent), but this machine allows {hard} (ulimit -n, RLIMIT_NOFILE; raising it needs root): raise it (ulimit -Hn {files}) or run fewer --modules"
    )
}

#[cfg(target_os = "linux")]
fn read_u64(path: &str) -> Option<u64> {
    std::fs::read_to_string(path).ok()?.trim().parse().ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_small_swarm_fits() {
        check(6).expect("6 agents fit any machine the tests run on");
    }

    #[test]
    fn an_impossible_swarm_is_refused_with_the_limit_named() {
        // More mappings than any vm.max_map_count allows by default (65530), and more
        // files than nr_open's default (1,048,576).
        let err = check(4_000_000).expect_err("refused").to_string();
        assert!(
            err.contains("RLIMIT_NOFILE") || err.contains("vm.max_map_count"),
            "{err}"
        );
        assert!(err.contains("--modules"), "{err}");
    }
}
