//! The asynchronous episode on the world-server's side: every agent acts on its own
//! clock; the world answers each request against the lattice as it is (the episode
//! core's asynchronous step) and finds the agents that fall silent.

use super::{World, WorldError};
use shared::messages::agent_to_world::AgentToWorld;
use shared::messages::world_to_agent::WorldToAgent;
use shared::transport::{Incoming, Received, StateBroadcast, Transport};
use std::time::{Duration, Instant};

impl<T: Transport + StateBroadcast> World<T> {
    /// One asynchronous episode: every agent acts on its own clock; each request is
    /// applied atomically, in arrival order, against the lattice as it is now, and answered
    /// exactly once. Ends when every module has taken T actions (or at the optional
    /// wall-clock limit, after which requests are answered as failed moves) or is inert.
    ///
    /// Inert modules get no `Start` and count as done. A module made inert mid-episode
    /// (`SetInert` from the coordinator: its agent died) keeps its cell and counts as done;
    /// its remaining actions are not taken. A module that sends nothing for the turn
    /// timeout while it still owes actions is reported (`AgentSilent`) and made inert, as
    /// in the synchronous episode, if the coordinator is there to hear it; else the
    /// episode fails.
    pub(super) fn run_async(&mut self, episode: u32, beta: f64) -> Result<(), WorldError> {
        self.core.begin_async();
        let n = self.core.modules();
        let steps = self.cfg.steps;
        let clocks = self.cfg.async_clocks();
        let limit = clocks.episode_time_limit_ms;
        // Silence is judged beyond the longest wait an agent's own clock may make between
        // two requests (period with jitter, times the longest hold).
        let own_wait = Duration::try_from_secs_f64(clocks.period * (1.0 + clocks.jitter) * 4e-3)
            .unwrap_or(Duration::MAX);
        let patience = self.opts.turn_timeout.saturating_add(own_wait);
        let began = Instant::now();
        for id in 0..n {
            if self.core.is_done(id) {
                continue;
            }
            let start = WorldToAgent::Start {
                module: id,
                episode,
                steps,
                beta,
            };
            if !self.send_to_agent(id, episode, &start)? {
                self.core.give_up(id);
            }
        }
        // When each module last made a valid request (or the episode began).
        let mut last_seen = vec![Instant::now(); n as usize];
        let mut last_sweep = Instant::now();
        let mut published = 0u64;
        while !self.core.all_done() {
            let msg = self.t.recv(Duration::from_millis(200))?;
            if msg.is_none() || last_sweep.elapsed() > Duration::from_millis(100) {
                last_sweep = Instant::now();
                self.sweep_silent(episode, patience, &last_seen)?;
            }
            let Some(Received { from, msg }) = msg else {
                continue;
            };
            let f = match msg {
                Incoming::Hot(f) => f,
                Incoming::Ctrl(_) if !self.sent_by_the_coordinator(from) => continue,
                Incoming::Ctrl(bytes) => {
                    if let Some(module) = self.control_mid_episode(&bytes)? {
                        let taken = self.core.taken(module);
                        if self.core.give_up(module) {
                            tracing::warn!(
                                module,
                                episode,
                                taken,
                                "module made inert mid-episode; its remaining actions are not taken"
                            );
                        }
                    }
                    continue;
                }
            };
            if !self.sent_by_its_module(from, &f) {
                continue;
            }
            let req = match AgentToWorld::decode(&f, self.cfg.actions.count()) {
                Ok(r) => r,
                Err(e) => {
                    refuse!(self, error = %e, "bad request refused");
                    continue;
                }
            };
            let id = req.module();
            if id >= n {
                refuse!(self, id, "request for an unknown module refused");
                continue;
            }
            let timed_out = limit > 0 && began.elapsed() > Duration::from_millis(limit);
            match req {
                AgentToWorld::Observe {
                    episode: e, seq, ..
                } if e == episode && seq == self.core.taken(id) && self.core.owes(id) => {
                    last_seen[id as usize] = Instant::now();
                    let reply = WorldToAgent::Observation {
                        module: id,
                        episode,
                        seq,
                        observation: self.core.observe(id),
                        beta,
                    };
                    if !self.send_to_agent(id, episode, &reply)? {
                        self.core.give_up(id);
                    }
                }
                AgentToWorld::ActAsync {
                    episode: e,
                    seq,
                    action,
                    ..
                } if e == episode && seq == self.core.taken(id) && self.core.owes(id) => {
                    last_seen[id as usize] = Instant::now();
                    let moved = self.core.act_async(id, usize::from(action), !timed_out);
                    let result = WorldToAgent::ActResult {
                        module: id,
                        episode,
                        seq,
                        moved,
                    };
                    if !self.send_to_agent(id, episode, &result)? {
                        self.core.give_up(id);
                    }
                    let requests = self.core.tally().requests;
                    if requests / u64::from(n) > published {
                        published = requests / u64::from(n);
                        self.publish(episode, published as u32);
                    }
                }
                other => {
                    refuse!(
                        self,
                        ?other,
                        "out-of-order, duplicate or inert module's request refused"
                    );
                }
            }
        }
        Ok(())
    }

    /// Asynchronous episodes: every module that still owes actions and made no request
    /// for `patience` (the turn timeout plus its own clock's longest wait) is reported to
    /// the coordinator and made inert (it counts as done); without a coordinator to tell,
    /// the episode fails.
    fn sweep_silent(
        &mut self,
        episode: u32,
        patience: Duration,
        last_seen: &[Instant],
    ) -> Result<(), WorldError> {
        let silent: Vec<u32> = (0..self.core.modules())
            .filter(|&i| !self.core.is_done(i) && last_seen[i as usize].elapsed() > patience)
            .collect();
        if silent.is_empty() {
            return Ok(());
        }
        if !self.coordinator_alive()? {
            return Err(WorldError::SilentWithoutCoordinator {
                episode,
                silent,
                patience,
            });
        }
        for id in silent {
            tracing::warn!(id, taken = self.core.taken(id), "asynchronous episode");
            self.report_silent(id, episode)?;
            self.core.give_up(id);
        }
        Ok(())
    }
}
