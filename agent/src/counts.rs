//! GAPS's per-episode experience counters N(o) and N(o, a).

use serde::{Deserialize, Serialize};
use shared::messages::coordinator_to_agent::WireCounts;

/// Dense counters with a list of the observations seen, so recording is O(1) and
/// clearing and exporting cost only what was touched.
#[derive(Clone, Debug)]
pub struct Counts {
    actions: usize,
    n: Vec<u32>,
    touched: Vec<u32>,
    seen: Vec<bool>,
}

impl Counts {
    pub fn new(observations: usize, actions: usize) -> Counts {
        Counts {
            actions,
            n: vec![0; observations * actions],
            touched: Vec::new(),
            seen: vec![false; observations],
        }
    }

    /// One step: action `a` taken after observation `o`.
    #[inline]
    pub fn record(&mut self, o: u32, a: usize) {
        let o = o as usize;
        if !self.seen[o] {
            self.seen[o] = true;
            self.touched.push(o as u32);
        }
        self.n[o * self.actions + a] += 1;
    }

    /// Adds another module's sparse counters (pooled learning).
    pub fn add(&mut self, s: &SparseCounts) {
        for (o, row) in s.rows() {
            for (a, &c) in row.iter().enumerate() {
                if c > 0 {
                    let oi = o as usize;
                    if !self.seen[oi] {
                        self.seen[oi] = true;
                        self.touched.push(o);
                    }
                    self.n[oi * self.actions + a] += c;
                }
            }
        }
    }

    /// The counters in canonical form: observations in increasing order.
    pub fn to_sparse(&self) -> SparseCounts {
        let mut obs = self.touched.clone();
        obs.sort_unstable();
        let mut counts = Vec::with_capacity(obs.len() * self.actions);
        for &o in &obs {
            let i = o as usize * self.actions;
            counts.extend_from_slice(&self.n[i..i + self.actions]);
        }
        SparseCounts {
            actions: self.actions as u32,
            obs,
            counts,
        }
    }

    pub fn clear(&mut self) {
        for &o in &self.touched {
            let i = o as usize * self.actions;
            self.n[i..i + self.actions].iter_mut().for_each(|c| *c = 0);
            self.seen[o as usize] = false;
        }
        self.touched.clear();
    }

    /// Total steps recorded.
    pub fn total(&self) -> u64 {
        self.touched
            .iter()
            .map(|&o| {
                let i = o as usize * self.actions;
                self.n[i..i + self.actions]
                    .iter()
                    .map(|&c| u64::from(c))
                    .sum::<u64>()
            })
            .sum()
    }
}

/// What is wrong with counters that came over the wire ([`SparseCounts::validate`]).
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum CountsError {
    #[error("counters for {got} actions, policy has {actions}")]
    Actions { got: u32, actions: usize },
    #[error("counter rows do not match the observation list")]
    Rows,
    #[error("observations not in increasing order")]
    OutOfOrder,
    #[error("observation out of range (policy has {observations})")]
    OutOfRange { observations: usize },
}

/// Counters in canonical sparse form: the rows of the observations seen, in increasing
/// order of observation. This is what agents send for pooled learning and what every
/// update iterates, so floating-point sums run in the same order everywhere.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct SparseCounts {
    pub actions: u32,
    pub obs: Vec<u32>,
    /// `obs.len() * actions` counts, row by row.
    pub counts: Vec<u32>,
}

impl SparseCounts {
    /// (observation, N(o, .)) rows in increasing order of observation.
    /// These counters as the wire carries them.
    pub fn to_wire(&self) -> WireCounts {
        WireCounts {
            actions: self.actions,
            obs: self.obs.clone(),
            counts: self.counts.clone(),
        }
    }

    /// Counters from the wire (check them with [`SparseCounts::validate`]).
    pub fn from_wire(c: WireCounts) -> SparseCounts {
        SparseCounts {
            actions: c.actions,
            obs: c.obs,
            counts: c.counts,
        }
    }

    pub fn rows(&self) -> impl Iterator<Item = (u32, &[u32])> {
        let a = self.actions.max(1) as usize;
        self.obs.iter().copied().zip(self.counts.chunks(a))
    }

    /// Checks the shape against a policy's (for counters that came over the wire).
    pub fn validate(&self, observations: usize, actions: usize) -> Result<(), CountsError> {
        if self.actions as usize != actions {
            return Err(CountsError::Actions {
                got: self.actions,
                actions,
            });
        }
        if self.counts.len() != self.obs.len() * actions {
            return Err(CountsError::Rows);
        }
        if self.obs.windows(2).any(|w| w[0] >= w[1]) {
            return Err(CountsError::OutOfOrder);
        }
        if self.obs.last().is_some_and(|&o| o as usize >= observations) {
            return Err(CountsError::OutOfRange { observations });
        }
        Ok(())
    }

    /// The sum of several modules' counters, in canonical form.
    pub fn sum<'a>(
        parts: impl IntoIterator<Item = &'a SparseCounts>,
        observations: usize,
        actions: usize,
    ) -> SparseCounts {
        let mut c = Counts::new(observations, actions);
        for p in parts {
            c.add(p);
        }
        c.to_sparse()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn record_export_clear() {
        let mut c = Counts::new(16, 9);
        c.record(5, 2);
        c.record(1, 0);
        c.record(5, 2);
        let s = c.to_sparse();
        assert_eq!(s.obs, vec![1, 5]);
        assert_eq!(s.counts[0], 1);
        assert_eq!(s.counts[9 + 2], 2);
        assert_eq!(c.total(), 3);
        c.clear();
        assert_eq!(c.to_sparse().obs.len(), 0);
        assert_eq!(c.total(), 0);
    }

    #[test]
    fn sums_are_order_independent() {
        let mut a = Counts::new(16, 9);
        a.record(3, 1);
        a.record(9, 8);
        let mut b = Counts::new(16, 9);
        b.record(9, 8);
        b.record(0, 4);
        let (sa, sb) = (a.to_sparse(), b.to_sparse());
        let ab = SparseCounts::sum([&sa, &sb], 16, 9);
        let ba = SparseCounts::sum([&sb, &sa], 16, 9);
        assert_eq!(ab, ba);
        assert_eq!(ab.obs, vec![0, 3, 9]);
        assert_eq!(ab.counts[2 * 9 + 8], 2);
        assert!(ab.validate(16, 9).is_ok());
        assert!(ab.validate(8, 9).is_err());
    }
}
