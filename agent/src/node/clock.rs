//! An asynchronous episode on the module's own clock: T times wait, ask the world for the
//! observation, choose, send the action; answer heartbeats all the while.

use super::{Agent, AgentError};
use shared::config::AsyncSpec;
use shared::messages::agent_to_world::AgentToWorld;
use shared::messages::coordinator_to_agent::CoordinatorToAgent;
use shared::messages::world_to_agent::WorldToAgent;
use shared::messages::{decode, Direction};
use shared::transport::{Incoming, Peer, Received, Transport};
use std::time::{Duration, Instant};

/// How long the module's clock waits before its next action: the period (ms) stretched
/// by the jitter (`u` uniform in [0, 1)) and by the previous action's hold (HOLD2,
/// HOLD4). A wait too long to represent (the configuration allows any finite period) is
/// `Duration::MAX`: the agent waits until the run ends.
pub fn clock_wait(spec: &AsyncSpec, u: f64, hold: u32) -> Duration {
    let jitter = 1.0 + spec.jitter * (2.0 * u - 1.0);
    let wait = spec.period * jitter * f64::from(hold) / 1000.0;
    Duration::try_from_secs_f64(wait).unwrap_or(Duration::MAX)
}

impl<T: Transport> Agent<T> {
    /// One asynchronous episode on this module's own clock: `steps` times, wait (the
    /// configured period with jitter, or not at all), ask for the observation, choose, and
    /// send the action; the world applies it when it arrives. Returns how many moved.
    pub(super) fn run_async_episode(
        &mut self,
        episode: u32,
        steps: u32,
    ) -> Result<u64, AgentError> {
        let spec = self.cfg.async_clocks();
        let me = self.me;
        let mut moved = 0;
        let mut hold = 1;
        for seq in 0..steps {
            if spec.period > 0.0 {
                let wait = clock_wait(&spec, shared::rng::unit(&mut self.clock), hold);
                self.nap(wait)?;
            }
            self.t.send_hot(
                Peer::World,
                &AgentToWorld::Observe {
                    module: me,
                    episode,
                    seq,
                }
                .encode(),
            )?;
            let observation = loop {
                match self.await_world()? {
                    WorldToAgent::Observation {
                        episode: e,
                        seq: s,
                        observation,
                        ..
                    } if e == episode && s == seq => break observation,
                    other => tracing::warn!(
                        module = me,
                        ?other,
                        "unexpected frame while waiting for an observation"
                    ),
                }
            };
            if observation as usize >= self.cfg.observation.count() {
                return Err(AgentError::ObservationOutOfRange(observation));
            }
            let a = self.learner.act(observation, &mut self.rng);
            hold = self.cfg.actions.hold(a);
            self.t.send_hot(
                Peer::World,
                &AgentToWorld::ActAsync {
                    module: me,
                    episode,
                    seq,
                    action: a as u8,
                }
                .encode(),
            )?;
            loop {
                match self.await_world()? {
                    WorldToAgent::ActResult {
                        episode: e,
                        seq: s,
                        moved: m,
                        ..
                    } if e == episode && s == seq => {
                        moved += u64::from(m);
                        break;
                    }
                    other => tracing::warn!(
                        module = me,
                        ?other,
                        "unexpected frame while waiting for an action's result"
                    ),
                }
            }
        }
        Ok(moved)
    }

    /// Waits `how_long` on the module's own clock, answering heartbeats meanwhile (nothing
    /// else is due to arrive: the world answers only requests). Sleeps in slices of at most
    /// 100 ms with a non-blocking look at the inbox before each: a timed wait on the inbox
    /// overshoots short waits by several milliseconds, a sleep does not.
    fn nap(&mut self, how_long: Duration) -> Result<(), AgentError> {
        // `None`: a wait past what the clock can represent, until the run ends.
        let until = Instant::now().checked_add(how_long);
        loop {
            while let Some(Received { from, msg }) = self.t.try_recv()? {
                match msg {
                    Incoming::Ctrl(bytes) => self.control_mid_episode(from, &bytes)?,
                    Incoming::Hot(f) => {
                        tracing::warn!(
                            module = self.me,
                            ?f,
                            "frame while waiting on my clock; ignored"
                        )
                    }
                }
            }
            let left = until.map_or(Duration::MAX, |u| {
                u.saturating_duration_since(Instant::now())
            });
            if left.is_zero() {
                return Ok(());
            }
            std::thread::sleep(left.min(Duration::from_millis(100)));
        }
    }

    /// A control message in the middle of an asynchronous episode: heartbeats are answered,
    /// `Shutdown` stops the agent, and anything else (the episode's `EpisodeEnd`, which can
    /// overtake the world's last `ActResult`: no order holds between two senders) is kept
    /// for when the episode is over (`Agent::deferred`).
    fn control_mid_episode(&mut self, from: Peer, bytes: &[u8]) -> Result<(), AgentError> {
        if shared::messages::direction_of(bytes) == Some(Direction::AgentToAgent as u8) {
            self.keep_agent_message(from, bytes);
            return Ok(());
        }
        if matches!(from, Peer::Agent(_)) {
            tracing::warn!(
                module = self.me,
                "an agent's message for the coordinator's direction; ignored"
            );
            return Ok(());
        }
        match decode::<CoordinatorToAgent>(Direction::CoordinatorToAgent, bytes) {
            Ok(CoordinatorToAgent::Ping { nonce }) => Ok(self.pong(nonce)?),
            Ok(CoordinatorToAgent::Shutdown) => Err(AgentError::ShutDownMidEpisode),
            Ok(other) => {
                tracing::debug!(module = self.me, ?other, "control message mid-episode kept");
                self.deferred.push(other);
                Ok(())
            }
            Err(e) => Err(AgentError::BadControl(e)),
        }
    }

    /// The next frame from the world (only heartbeats and `Shutdown` come mid-episode).
    fn await_world(&mut self) -> Result<WorldToAgent, AgentError> {
        let started = Instant::now();
        loop {
            match self.t.recv(Duration::from_millis(250))? {
                Some(Received {
                    msg: Incoming::Hot(f),
                    ..
                }) => match WorldToAgent::decode(&f) {
                    Ok(m) => return Ok(m),
                    Err(e) => {
                        tracing::warn!(module = self.me, error = %e, "undecodable frame; ignored")
                    }
                },
                Some(Received {
                    from,
                    msg: Incoming::Ctrl(bytes),
                }) => self.control_mid_episode(from, &bytes)?,
                None => {
                    // A watched agent leaves the world-server to the coordinator (it stops
                    // the run's processes when the world dies: shared::guard) and looks
                    // at its parent only; otherwise the transport's liveness, after 2 s.
                    if self.opts.parent.is_supervised() {
                        if self.opts.parent.gone() {
                            return Err(AgentError::OrphanedParent);
                        }
                    } else if started.elapsed() > Duration::from_secs(2)
                        && !self.t.peer_alive(Peer::World)?
                    {
                        return Err(AgentError::WorldGone);
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clock_waits_follow_the_period_jitter_and_hold() {
        let spec = AsyncSpec {
            period: 10.0,
            jitter: 0.5,
            ..AsyncSpec::default()
        };
        assert_eq!(clock_wait(&spec, 0.5, 1), Duration::from_millis(10));
        assert_eq!(clock_wait(&spec, 0.0, 1), Duration::from_millis(5));
        assert_eq!(clock_wait(&spec, 0.5, 4), Duration::from_millis(40));
    }

    /// The configuration allows any finite period; one too long for a `Duration` used to
    /// panic the agent (`Duration::from_secs_f64`).
    #[test]
    fn a_huge_period_waits_forever_instead_of_panicking() {
        let spec = AsyncSpec {
            period: 1e300,
            ..AsyncSpec::default()
        };
        assert_eq!(clock_wait(&spec, 0.5, 4), Duration::MAX);
        assert!(Instant::now().checked_add(Duration::MAX).is_none());
    }
}
