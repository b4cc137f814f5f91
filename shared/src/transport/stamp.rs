//! Which process owns a run: its pid and its start time, so that a later process given
//! the same pid is not mistaken for the owner (see the `sweep` module for how the iceoryx2
//! backend uses it). Needs nothing but `/proc`.

/// A process, told apart from a later one with the same pid by its start time.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ProcessStamp {
    pub pid: u32,
    /// Clock ticks since boot at which the process started (0: unknown).
    pub start: u64,
}

impl ProcessStamp {
    /// Process `pid`'s stamp, if it exists.
    pub fn of(pid: u32) -> Option<ProcessStamp> {
        read_stat(pid).map(|(_, start)| ProcessStamp { pid, start })
    }

    /// This process's stamp.
    pub fn me() -> ProcessStamp {
        let pid = std::process::id();
        ProcessStamp::of(pid).unwrap_or(ProcessStamp { pid, start: 0 })
    }

    /// Whether this very process still runs (not a zombie, not a later process that
    /// was given the same pid).
    pub fn is_alive(&self) -> bool {
        match read_stat(self.pid) {
            Some((state, start)) => {
                !matches!(state, 'Z' | 'X' | 'x') && (self.start == 0 || start == self.start)
            }
            None => false,
        }
    }

    /// `<pid hex>p<start hex>`: letters and digits only, at most 16 characters on Linux
    /// (pids below 2^22, start times below 2^36 ticks: 21 years of uptime).
    pub fn encode(&self) -> String {
        format!("{:x}p{:x}", self.pid, self.start)
    }

    /// The stamp `encode` wrote, if `s` is one.
    pub fn decode(s: &str) -> Option<ProcessStamp> {
        let (p, t) = s.split_once('p')?;
        let hex = |x: &str, max: usize| {
            !x.is_empty()
                && x.len() <= max
                && x.bytes()
                    .all(|b| b.is_ascii_digit() || (b'a'..=b'f').contains(&b))
        };
        if !hex(p, 8) || !hex(t, 16) {
            return None;
        }
        Some(ProcessStamp {
            pid: u32::from_str_radix(p, 16).ok()?,
            start: u64::from_str_radix(t, 16).ok()?,
        })
    }

    /// The owner stamp a run id begins with (its first `-`-separated part), if any.
    pub fn of_run_id(run_id: &str) -> Option<ProcessStamp> {
        ProcessStamp::decode(run_id.split('-').next()?)
    }

    /// The owner stamp of the run whose files begin with `prefix` (`rl-<id>_`).
    pub fn of_prefix(prefix: &str) -> Option<ProcessStamp> {
        ProcessStamp::of_run_id(prefix.strip_prefix("rl-")?.strip_suffix('_')?)
    }
}

/// Process `pid`'s state letter and start time, from `/proc/PID/stat`.
fn read_stat(pid: u32) -> Option<(char, u64)> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // The command name (field 2) is in parentheses and may hold anything.
    let (_, rest) = stat.rsplit_once(')')?;
    let mut fields = rest.split_whitespace();
    let state = fields.next()?.chars().next()?; // field 3
    let start = fields.nth(18)?.parse().ok()?; // field 22
    Some((state, start))
}
