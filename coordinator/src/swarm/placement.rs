//! Where the swarm's processes run (`coordinator swarm --placement`).
//!
//! A synchronous round is a chain of turns: the world wakes one agent, the agent answers
//! and wakes the world, and so on, one process awake at a time. Waking a process on
//! another core costs about ten times a switch on the same core (an inter-processor
//! interrupt and a cold cache, ~80 us against ~7 us a round trip on the 2-core machine of
//! BENCHMARKS.md), and nothing runs in parallel anyway: so a synchronous swarm runs all
//! its processes on **one core** by default (`one-core`). Asynchronous runs let their
//! turns overlap and are **spread** over the cores the coordinator may use.
//!
//! | placement | world-server, agents (IGAPS's later ones, restarted ones) and coordinator |
//! |---|---|
//! | `one-core` | one core: the least busy of those this process may use (`sched_getaffinity`), over a short look at `/proc/stat`; ties go to the highest core |
//! | `spread` | every core this process may use (the kernel places them) |
//! | `LIST` (`0`, `2-3`, `0,2`) | those cores, which this process must be allowed |
//!
//! A placement holds once the start-up is over: the world-server and the agents start on
//! every core the coordinator may use, and when all have registered they move, the
//! coordinator's own threads too, to the placement's cores
//! ([`super::nodes::Nodes::place`]; its per-episode messages then stay on that core). A
//! thousand agents started on one core took 1.8 times as long (BENCHMARKS.md). Nodes
//! started after that (IGAPS's later agents, restarted ones) inherit the coordinator's
//! mask, or, if it runs elsewhere, have it set between fork and exec
//! ([`shared::cpus::Affinity::apply`]): on the placement from their first instruction.
//! When the run is over, every process may use the coordinator's cores again
//! ([`super::nodes::Nodes::release`]): a thousand agents ending on one core (unmapping
//! their shared memory) kept it busy for seconds and starved the coordinator's sends.
//!
//! The catch of one core: the kernel can no longer move the swarm away from other work
//! on that core. On a loaded machine `spread` (or a `LIST` away from the load) may be
//! faster; BENCHMARKS.md measures both.

use anyhow::{bail, Context, Result};
use shared::config::Execution;
use shared::cpus::{CpuListError, CpuSet};
use std::fmt;
use std::str::FromStr;
use std::time::Duration;

/// The placement asked for on the command line.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Placement {
    /// Every process on one core, chosen at start.
    OneCore,
    /// Every process may run on any of the coordinator's cores.
    Spread,
    /// Every process on these cores.
    List(CpuSet),
}

/// A placement that does not read.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
#[error("expected one-core, spread or a list of cores (e.g. 0,2-3): {0}")]
pub struct PlacementError(#[from] CpuListError);

impl FromStr for Placement {
    type Err = PlacementError;
    fn from_str(s: &str) -> Result<Placement, PlacementError> {
        match s {
            "one-core" => Ok(Placement::OneCore),
            "spread" => Ok(Placement::Spread),
            list => Ok(Placement::List(CpuSet::parse(list)?)),
        }
    }
}

impl fmt::Display for Placement {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Placement::OneCore => f.write_str("one-core"),
            Placement::Spread => f.write_str("spread"),
            Placement::List(c) => write!(f, "{c}"),
        }
    }
}

impl Placement {
    /// The default for a run in `execution` mode.
    pub fn default_for(execution: Execution) -> Placement {
        match execution {
            Execution::Sync => Placement::OneCore,
            Execution::Async => Placement::Spread,
        }
    }
}

/// A placement made concrete: the cores and why.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Cores {
    /// Every process of the run goes here.
    pub cores: CpuSet,
    /// The cores the coordinator was allowed when it started.
    pub allowed: CpuSet,
    /// For the log: what was asked, what came of it, and why.
    pub reason: String,
}

impl Cores {
    /// Whether the processes are held to fewer cores than the coordinator was allowed.
    pub fn restricts(&self) -> bool {
        self.cores != self.allowed
    }
}

/// Resolves `asked` (`None`: the default of `execution`) against the cores this process
/// may use.
pub fn resolve(asked: Option<&Placement>, execution: Execution) -> Result<Cores> {
    let allowed = CpuSet::of_this_thread().context("reading this process's CPU affinity")?;
    let busy = || busy_jiffies(Duration::from_millis(100));
    resolve_in(asked, execution, allowed, busy)
}

/// [`resolve`] with the allowed cores and the look at their load given (tests).
fn resolve_in(
    asked: Option<&Placement>,
    execution: Execution,
    allowed: CpuSet,
    busy: impl FnOnce() -> Option<Vec<(usize, u64)>>,
) -> Result<Cores> {
    let mode = match execution {
        Execution::Sync => "synchronous",
        Execution::Async => "asynchronous",
    };
    let (placement, why_default) = match asked {
        Some(p) => (p.clone(), None),
        None => {
            let p = Placement::default_for(execution);
            let why = match execution {
                Execution::Sync => "the default of a synchronous run: its turns run one at a time, and a wake-up on the same core costs far less than one across cores",
                Execution::Async => "the default of an asynchronous run: its agents' turns overlap",
            };
            (p, Some(why))
        }
    };
    let why = why_default.unwrap_or("asked for");
    let (cores, how) = match &placement {
        Placement::Spread => (
            allowed.clone(),
            format!("the processes may run on any of cores {allowed}"),
        ),
        Placement::List(list) => {
            let outside = list.outside(&allowed);
            if !outside.is_empty() {
                bail!(
                    "--placement {list}: this process may only use cores {allowed} (core {} is not among them)",
                    outside[0]
                );
            }
            let noun = if list.len() == 1 { "core" } else { "cores" };
            (list.clone(), format!("every process on {noun} {list}"))
        }
        Placement::OneCore => {
            let (core, how) = idlest(&allowed, busy());
            (
                CpuSet::one(core),
                format!("every process on core {core} ({how}, of cores {allowed})"),
            )
        }
    };
    Ok(Cores {
        reason: format!("placement {placement} ({mode} run; {why}): {how}"),
        cores,
        allowed,
    })
}

/// The core of `allowed` that was least busy (fewest busy jiffies in `busy`), the highest
/// one on a tie, and how it was chosen.
fn idlest(allowed: &CpuSet, busy: Option<Vec<(usize, u64)>>) -> (usize, String) {
    let Some(busy) = busy else {
        return (
            allowed.last(),
            "the highest: /proc/stat could not be read".into(),
        );
    };
    let mut best: Option<(u64, usize)> = None;
    for &c in allowed.cores() {
        let Some(&(_, b)) = busy.iter().find(|(k, _)| *k == c) else {
            continue;
        };
        // `>=`: the highest core wins a tie (core 0 takes more of the interrupts).
        if best.is_none_or(|(bb, _)| bb >= b) {
            best = Some((b, c));
        }
    }
    match best {
        Some((b, c)) => (c, format!("the least busy over 100 ms: {b} busy jiffies")),
        None => (allowed.last(), "the highest".into()),
    }
}

/// Busy jiffies (all but idle and iowait) of each core over `window`, from `/proc/stat`.
fn busy_jiffies(window: Duration) -> Option<Vec<(usize, u64)>> {
    let read = || -> Option<Vec<(usize, u64)>> {
        let text = std::fs::read_to_string("/proc/stat").ok()?;
        let mut out = Vec::new();
        for line in text.lines() {
            let mut f = line.split_whitespace();
            let Some(core) = f
                .next()
                .and_then(|n| n.strip_prefix("cpu"))
                .and_then(|n| n.parse::<usize>().ok())
            else {
                continue;
            };
            let v: Vec<u64> = f.filter_map(|x| x.parse().ok()).collect();
            // user nice system idle iowait irq softirq steal ...
            let busy: u64 = v
                .iter()
                .enumerate()
                .filter(|(i, _)| *i != 3 && *i != 4)
                .map(|(_, x)| x)
                .sum();
            out.push((core, busy));
        }
        Some(out)
    };
    let before = read()?;
    std::thread::sleep(window);
    let after = read()?;
    Some(
        after
            .iter()
            .filter_map(|&(c, a)| {
                let (_, b) = before.iter().find(|(k, _)| *k == c)?;
                Some((c, a.saturating_sub(*b)))
            })
            .collect(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn set(s: &str) -> CpuSet {
        CpuSet::parse(s).expect("set")
    }

    #[test]
    fn placements_read_and_print() {
        for (text, p) in [
            ("one-core", Placement::OneCore),
            ("spread", Placement::Spread),
            ("0,2-3", Placement::List(set("0,2-3"))),
        ] {
            assert_eq!(text.parse::<Placement>().expect(text), p);
            assert_eq!(p.to_string(), text);
        }
        for bad in ["", "one", "1-0", "x,1"] {
            let e = bad.parse::<Placement>().expect_err(bad);
            assert!(e.to_string().contains("one-core, spread"), "{bad}: {e}");
        }
    }

    #[test]
    fn synchronous_runs_take_one_core_and_asynchronous_ones_spread() {
        let sync = resolve_in(None, Execution::Sync, set("0-3"), || {
            Some(vec![(0, 9), (1, 2), (2, 5), (3, 7)])
        })
        .expect("sync");
        assert_eq!(sync.cores, set("1"), "the least busy core");
        assert!(sync.restricts());
        assert!(sync.reason.contains("synchronous"), "{}", sync.reason);
        let asy = resolve_in(None, Execution::Async, set("0-3"), || unreachable!()).expect("async");
        assert_eq!(asy.cores, set("0-3"));
        assert!(!asy.restricts());
        assert!(asy.reason.contains("overlap"), "{}", asy.reason);
    }

    #[test]
    fn one_core_is_among_the_allowed_ones_highest_on_a_tie() {
        let p = Some(&Placement::OneCore);
        // core 1 is idlest but not allowed
        let c = resolve_in(p, Execution::Async, set("0,2-3"), || {
            Some(vec![(0, 3), (1, 0), (2, 3), (3, 3)])
        })
        .expect("one-core");
        assert_eq!(c.cores, set("3"));
        let c = resolve_in(p, Execution::Sync, set("0,2"), || None).expect("no /proc/stat");
        assert_eq!(c.cores, set("2"));
        assert!(c.reason.contains("could not be read"), "{}", c.reason);
    }

    #[test]
    fn a_list_must_be_allowed() {
        let p = Placement::List(set("1-2"));
        let c = resolve_in(Some(&p), Execution::Sync, set("0-3"), || unreachable!()).expect("ok");
        assert_eq!(c.cores, set("1-2"));
        assert!(
            c.reason.ends_with("every process on cores 1-2"),
            "{}",
            c.reason
        );
        let one = Placement::List(set("3"));
        let c = resolve_in(Some(&one), Execution::Sync, set("0-3"), || unreachable!()).expect("ok");
        assert!(
            c.reason.ends_with("every process on core 3"),
            "{}",
            c.reason
        );
        let e = resolve_in(Some(&p), Execution::Sync, set("0-1"), || unreachable!())
            .expect_err("core 2 not allowed");
        assert!(e.to_string().contains("core 2"), "{e}");
    }
}
