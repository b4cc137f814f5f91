//! Waiting for one answer from each living agent (counters, updates, states, restores):
//! a silent one is taken for dead after the agent timeout.

use super::driver::Driver;
use super::failures::world_saw_gone;
use super::inbox::Up;
use super::nodes::Nodes;
use anyhow::{bail, Result};
use shared::messages::agent_to_coordinator::AgentToCoordinator;
use shared::messages::world_to_coordinator::WorldToCoordinator;
use shared::transport::Transport;

impl<T: Transport, N: Nodes> Driver<T, N> {
    /// Collects one message of each living agent that `pick` accepts (`pick` returns the
    /// module it came from), taking a silent one for dead after the agent timeout.
    pub(super) fn collect<V>(
        &mut self,
        what: &str,
        pick: impl FnMut(AgentToCoordinator) -> Result<(u32, V), AgentToCoordinator>,
    ) -> Result<Vec<Option<V>>> {
        let all: Vec<u32> = (0..self.roster.n).collect();
        self.collect_from(&all, what, pick)
    }

    /// As [`Driver::collect`], from the living agents among `from` only.
    pub(super) fn collect_from<V>(
        &mut self,
        from: &[u32],
        what: &str,
        mut pick: impl FnMut(AgentToCoordinator) -> Result<(u32, V), AgentToCoordinator>,
    ) -> Result<Vec<Option<V>>> {
        let n = self.roster.n as usize;
        let mut got: Vec<Option<V>> = (0..n).map(|_| None).collect();
        let mut killed = vec![false; n];
        let mut wanted = vec![false; n];
        for &i in from {
            if let Some(w) = wanted.get_mut(i as usize) {
                *w = true;
            }
        }
        // The agents still to answer, counted once and then kept by each answer (a
        // message costs the same at any size); counted again only after a death.
        let unanswered = |d: &Self, got: &[Option<V>]| -> Vec<u32> {
            d.living()
                .filter(|&i| wanted[i as usize] && got[i as usize].is_none())
                .collect()
        };
        let mut left = unanswered(self, &got).len();
        loop {
            if left == 0 {
                return Ok(got);
            }
            match self.poll(what, self.opts.agent_timeout)? {
                None => {
                    let fresh: Vec<u32> = unanswered(self, &got)
                        .into_iter()
                        .filter(|&i| !std::mem::replace(&mut killed[i as usize], true))
                        .collect();
                    if fresh.is_empty() {
                        bail!("agents killed for silence did not exit while waiting for {what}");
                    }
                    self.kill_silent(&fresh, what);
                }
                Some(Up::Died(i, why)) => {
                    self.on_death(i, &why)?;
                    left = unanswered(self, &got).len();
                }
                Some(Up::Agent(AgentToCoordinator::Problem { module, message })) => {
                    bail!("agent {module}: {message}")
                }
                Some(Up::Agent(m)) => match pick(m) {
                    Ok((i, v)) if i < self.roster.n && !self.is_dead(i) => {
                        let slot = &mut got[i as usize];
                        if slot.is_none() && wanted[i as usize] {
                            left -= 1;
                        }
                        slot.get_or_insert(v);
                    }
                    Ok((i, _)) => {
                        tracing::warn!(module = i, "message from a dead or unknown module ignored")
                    }
                    Err(m) => {
                        tracing::warn!(?m, "unexpected message while waiting for {what}; ignored")
                    }
                },
                Some(Up::World(WorldToCoordinator::AgentSilent { module, episode })) => {
                    self.silent(module, episode)?;
                    left = unanswered(self, &got).len();
                }
                Some(Up::World(WorldToCoordinator::AgentGone { module, episode })) => {
                    self.gone(module, &world_saw_gone(episode))?;
                    left = unanswered(self, &got).len();
                }
                Some(Up::World(m)) => bail!(
                    "unexpected message from the world-server while waiting for {what}: {m:?}"
                ),
            }
        }
    }
}
