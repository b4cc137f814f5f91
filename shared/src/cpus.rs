//! Sets of CPU cores and where processes may run (Linux `sched_getaffinity` /
//! `sched_setaffinity`): the placement of a swarm's processes (`coordinator swarm
//! --placement`) and of the benchmarks' ping-pong.
//!
//! A [`CpuSet`] is written as Linux writes `Cpus_allowed_list` in `/proc/PID/status` and
//! `taskset -c` reads it: `0-3,6`.

use std::fmt;

/// A non-empty set of CPU core ids, in increasing order.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub struct CpuSet {
    cores: Vec<usize>,
}

/// A core list that cannot be read.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum CpuListError {
    #[error("empty core list")]
    Empty,
    #[error("`{0}` is not a core number or a range of them (e.g. `0-3,6`)")]
    Bad(String),
    #[error("core {0} is beyond the {MAX_CORES} cores this build can address")]
    TooLarge(usize),
}

/// Cores a set may name (the size of Linux's `cpu_set_t`).
pub const MAX_CORES: usize = 1024;

#[cfg(target_os = "linux")]
const _: () = assert!(MAX_CORES <= rustix::thread::CpuSet::MAX_CPU);

impl CpuSet {
    /// The set of `cores` (any order, repeats allowed); `None` if empty.
    pub fn new(cores: impl IntoIterator<Item = usize>) -> Option<CpuSet> {
        let mut cores: Vec<usize> = cores.into_iter().collect();
        cores.sort_unstable();
        cores.dedup();
        (!cores.is_empty()).then_some(CpuSet { cores })
    }

    /// The one core `core`.
    pub fn one(core: usize) -> CpuSet {
        CpuSet { cores: vec![core] }
    }

    /// Reads a core list: numbers and ranges separated by commas (`0-3,6`).
    pub fn parse(list: &str) -> Result<CpuSet, CpuListError> {
        let mut cores = Vec::new();
        for part in list.split(',').map(str::trim).filter(|p| !p.is_empty()) {
            let num = |s: &str| -> Result<usize, CpuListError> {
                let n: usize = s
                    .trim()
                    .parse()
                    .map_err(|_| CpuListError::Bad(part.to_string()))?;
                if n >= MAX_CORES {
                    return Err(CpuListError::TooLarge(n));
                }
                Ok(n)
            };
            match part.split_once('-') {
                Some((a, b)) => {
                    let (a, b) = (num(a)?, num(b)?);
                    if a > b {
                        return Err(CpuListError::Bad(part.to_string()));
                    }
                    cores.extend(a..=b);
                }
                None => cores.push(num(part)?),
            }
        }
        CpuSet::new(cores).ok_or(CpuListError::Empty)
    }

    pub fn cores(&self) -> &[usize] {
        &self.cores
    }

    pub fn len(&self) -> usize {
        self.cores.len()
    }

    /// Never true (a set has at least one core); for clippy's sake.
    pub fn is_empty(&self) -> bool {
        self.cores.is_empty()
    }

    pub fn contains(&self, core: usize) -> bool {
        self.cores.binary_search(&core).is_ok()
    }

    /// The cores of `self` that `other` lacks.
    pub fn outside(&self, other: &CpuSet) -> Vec<usize> {
        self.cores
            .iter()
            .copied()
            .filter(|&c| !other.contains(c))
            .collect()
    }

    /// The highest core of the set.
    pub fn last(&self) -> usize {
        self.cores[self.cores.len() - 1]
    }

    /// The cores the calling thread may run on.
    pub fn of_this_thread() -> std::io::Result<CpuSet> {
        Self::of_task(0)
    }

    /// The cores task (thread or process) `tid` may run on; 0 is the calling thread.
    pub fn of_task(tid: u32) -> std::io::Result<CpuSet> {
        #[cfg(target_os = "linux")]
        {
            let set = rustix::thread::sched_getaffinity(pid(tid))?;
            let cores = (0..MAX_CORES).filter(|&c| set.is_set(c));
            CpuSet::new(cores).ok_or_else(|| std::io::Error::other("empty affinity mask"))
        }
        #[cfg(not(target_os = "linux"))]
        {
            let _ = tid;
            Err(std::io::Error::from(std::io::ErrorKind::Unsupported))
        }
    }

    /// The set as the kernel takes it, built ahead (e.g. before a fork: applying it with
    /// [`Affinity::apply`] allocates nothing).
    pub fn affinity(&self) -> Affinity {
        Affinity::of(self)
    }

    /// Moves every thread of this process onto these cores (threads started later
    /// inherit the mask of the thread that starts them).
    pub fn pin_this_process(&self) -> std::io::Result<()> {
        self.pin_tasks("/proc/self/task")
    }

    /// Moves every thread of process `pid` onto these cores (it must be ours to move: a
    /// child of the same user). A thread it starts meanwhile inherits the mask of the
    /// thread that starts it.
    pub fn pin_process(&self, pid: u32) -> std::io::Result<()> {
        self.pin_tasks(&format!("/proc/{pid}/task"))
    }

    /// Applies the set to every task listed in `dir` (a `/proc/.../task`).
    fn pin_tasks(&self, dir: &str) -> std::io::Result<()> {
        let a = self.affinity();
        for t in std::fs::read_dir(dir)? {
            let tid: u32 = t?
                .file_name()
                .to_str()
                .and_then(|s| s.parse().ok())
                .ok_or_else(|| std::io::Error::other(format!("odd entry in {dir}")))?;
            a.apply(tid)?;
        }
        Ok(())
    }
}

impl fmt::Display for CpuSet {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let mut first = true;
        let mut i = 0;
        while i < self.cores.len() {
            let start = self.cores[i];
            let mut end = start;
            while i + 1 < self.cores.len() && self.cores[i + 1] == end + 1 {
                i += 1;
                end = self.cores[i];
            }
            if !first {
                f.write_str(",")?;
            }
            first = false;
            if end == start {
                write!(f, "{start}")?;
            } else {
                write!(f, "{start}-{end}")?;
            }
            i += 1;
        }
        Ok(())
    }
}

/// Task `tid` as the scheduler's calls name it (`None`, the calling thread, for 0).
#[cfg(target_os = "linux")]
fn pid(tid: u32) -> Option<rustix::process::Pid> {
    rustix::process::Pid::from_raw(tid as i32)
}

/// A [`CpuSet`] in the kernel's form, to apply between fork and exec.
#[derive(Clone, Copy)]
pub struct Affinity {
    #[cfg(target_os = "linux")]
    set: rustix::thread::CpuSet,
}

impl fmt::Debug for Affinity {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("Affinity")
    }
}

impl Affinity {
    fn of(cpus: &CpuSet) -> Affinity {
        #[cfg(target_os = "linux")]
        {
            // Every core is below MAX_CORES (the set's capacity).
            let mut set = rustix::thread::CpuSet::new();
            for &c in cpus.cores() {
                set.set(c);
            }
            Affinity { set }
        }
        #[cfg(not(target_os = "linux"))]
        {
            let _ = cpus;
            Affinity {}
        }
    }

    /// Restricts task `tid` (0: the calling thread) to the set. One system call, no
    /// allocation: safe between fork and exec.
    pub fn apply(&self, tid: u32) -> std::io::Result<()> {
        #[cfg(target_os = "linux")]
        {
            // One system call on the set we own; async-signal-safe.
            Ok(rustix::thread::sched_setaffinity(pid(tid), &self.set)?)
        }
        #[cfg(not(target_os = "linux"))]
        {
            let _ = tid;
            Err(std::io::Error::from(std::io::ErrorKind::Unsupported))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lists_read_and_write_as_linux_writes_them() {
        for (text, cores, shown) in [
            ("0", vec![0], "0"),
            ("0-3,6", vec![0, 1, 2, 3, 6], "0-3,6"),
            ("3,1,2", vec![1, 2, 3], "1-3"),
            (" 5 , 0-1 ", vec![0, 1, 5], "0-1,5"),
            ("2,2", vec![2], "2"),
        ] {
            let s = CpuSet::parse(text).expect(text);
            assert_eq!(s.cores(), cores.as_slice(), "{text}");
            assert_eq!(s.to_string(), shown);
            assert_eq!(CpuSet::parse(shown).expect("shown"), s);
        }
        assert_eq!(CpuSet::parse(""), Err(CpuListError::Empty));
        assert_eq!(CpuSet::parse(" , "), Err(CpuListError::Empty));
        assert!(matches!(CpuSet::parse("a"), Err(CpuListError::Bad(_))));
        assert!(matches!(CpuSet::parse("3-1"), Err(CpuListError::Bad(_))));
        assert!(matches!(CpuSet::parse("-1"), Err(CpuListError::Bad(_))));
        assert_eq!(CpuSet::parse("5000"), Err(CpuListError::TooLarge(5000)));
        let s = CpuSet::parse("0-1,4").expect("set");
        assert_eq!(s.outside(&CpuSet::parse("1-3").expect("set")), vec![0, 4]);
        assert_eq!(s.last(), 4);
        assert!(s.contains(4) && !s.contains(2));
    }

    /// A child process pinned from outside runs on that core, every thread of it; a
    /// process that is not there is an error.
    #[cfg(target_os = "linux")]
    #[test]
    fn a_child_process_moves_to_the_cores_it_is_pinned_to() {
        let core = CpuSet::one(CpuSet::of_this_thread().expect("affinity").last());
        let mut child = std::process::Command::new("sleep")
            .arg("10")
            .spawn()
            .expect("sleep");
        let pinned = core.pin_process(child.id());
        let status = std::fs::read_to_string(format!("/proc/{}/status", child.id()));
        let _ = child.kill();
        let _ = child.wait();
        pinned.expect("pinned");
        let status = status.expect("the child's status");
        let line = status
            .lines()
            .find_map(|l| l.strip_prefix("Cpus_allowed_list:"))
            .expect("Cpus_allowed_list");
        assert_eq!(line.trim(), core.to_string());
        // Above the kernel's largest pid (4194304).
        assert!(core.pin_process(1 << 23).is_err());
    }

    /// A thread pinned to one of its cores reports that core, as /proc does.
    #[cfg(target_os = "linux")]
    #[test]
    fn a_thread_pinned_to_a_core_runs_there() {
        std::thread::spawn(|| {
            let mine = CpuSet::of_this_thread().expect("affinity");
            let core = CpuSet::one(mine.last());
            core.affinity().apply(0).expect("set affinity");
            assert_eq!(CpuSet::of_this_thread().expect("affinity"), core);
            let status = std::fs::read_to_string("/proc/thread-self/status").expect("status");
            let line = status
                .lines()
                .find_map(|l| l.strip_prefix("Cpus_allowed_list:"))
                .expect("Cpus_allowed_list");
            assert_eq!(line.trim(), core.to_string());
        })
        .join()
        .expect("thread");
    }
}
