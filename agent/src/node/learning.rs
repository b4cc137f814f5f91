//! The coordinator's messages to an agent: learning at an episode's end (its own
//! counters, or the pooled sum), writing its policy, checkpoints (its state out and back
//! in), heartbeats.

use super::{Agent, AgentError};
use crate::SparseCounts;
use shared::config::Learning;
use shared::messages::agent_to_coordinator::AgentToCoordinator;
use shared::messages::coordinator_to_agent::CoordinatorToAgent;
use shared::rng;
use shared::transport::Transport;

impl<T: Transport> Agent<T> {
    /// A control message from the coordinator between episodes (`Shutdown` is the run
    /// loop's).
    pub(super) fn on_coordinator(&mut self, m: CoordinatorToAgent) -> Result<(), AgentError> {
        let me = self.me;
        match m {
            CoordinatorToAgent::Welcome => self.welcomed = true,
            CoordinatorToAgent::EpisodeEnd { episode, reward } => {
                self.on_episode_end(episode, reward)?
            }
            CoordinatorToAgent::PooledUpdate {
                episode,
                reward,
                counts,
            } => {
                let c = SparseCounts::from_wire(counts);
                if let Err(why) = c.validate(self.cfg.observation.count(), self.cfg.actions.count())
                {
                    return Err(AgentError::BadCounts { episode, why });
                }
                self.learner.update(&c, reward);
                self.send_updated(episode)?;
            }
            CoordinatorToAgent::SavePolicy { path, beta, note } => {
                let file = self.learner.policy.to_file(beta, &note);
                file.save(std::path::Path::new(&path))?;
                self.tell_coordinator(&AgentToCoordinator::Saved { module: me, path })?;
            }
            CoordinatorToAgent::Ping { nonce } => self.pong(nonce)?,
            CoordinatorToAgent::DumpState { episode } => {
                let msg = self.dump_state(episode);
                self.tell_coordinator(&msg)?;
            }
            CoordinatorToAgent::RestoreState { policy, rng: state } => {
                self.restore_state(&policy, &state)?;
                self.tell_coordinator(&AgentToCoordinator::Restored { module: me })?;
            }
            CoordinatorToAgent::Shutdown => {}
        }
        Ok(())
    }

    /// Learns from episode `episode`'s counters (settled) and its `reward`: pooled learners
    /// send them to the coordinator, the others update.
    pub(super) fn learn(&mut self, episode: u32, reward: f64) -> Result<(), AgentError> {
        if self.cfg.learning == Learning::Pooled {
            return self.send_counts(episode);
        }
        let counts = self.learner.episode_counts();
        self.learner.update(&counts, reward);
        self.send_updated(episode)
    }

    /// A pooled learner's counters of episode `episode` (settled), to the coordinator.
    pub(super) fn send_counts(&mut self, episode: u32) -> Result<(), AgentError> {
        let counts = self.learner.episode_counts().to_wire();
        Ok(self.tell_coordinator(&AgentToCoordinator::Counts {
            module: self.me,
            episode,
            counts,
        })?)
    }

    /// I applied the update of `episode`.
    fn send_updated(&mut self, episode: u32) -> Result<(), AgentError> {
        let msg = AgentToCoordinator::Updated {
            module: self.me,
            episode,
            checksum: self.learner.checksum(),
            moved: self.moved,
        };
        Ok(self.tell_coordinator(&msg)?)
    }

    /// The learner's state for a checkpoint: its policy (as policy file bytes; between
    /// episodes that is all a GAPS learner holds) and its random generator.
    fn dump_state(&self, episode: u32) -> AgentToCoordinator {
        let note = format!("module {} after {episode} episodes", self.me);
        AgentToCoordinator::State {
            module: self.me,
            episode,
            policy: self
                .learner
                .policy
                .to_file(self.learner.sampler.beta(), &note)
                .to_bytes(),
            rng: rng::save_state(&self.rng),
        }
    }

    /// Takes a checkpoint's policy and generator state (resume, restart); refuses a
    /// damaged or mismatched one and then keeps its own.
    fn restore_state(&mut self, policy: &[u8], state: &[u8]) -> Result<(), AgentError> {
        let restored = rng::load_state(state).ok_or(AgentError::BadRng)?;
        self.learner
            .restore_policy(policy, "the coordinator's restored policy")?;
        self.rng = restored;
        Ok(())
    }
}
