//! What the world-server refuses: frames in another module's name, control messages not
//! from the coordinator, requests out of turn; counted, and logged without flooding.

use super::World;
use shared::transport::{HotFrame, Peer, StateBroadcast, Transport};

/// Refusals per episode logged one by one at `warn`.
pub(super) const LOUD_REFUSALS: u64 = 20;

impl<T: Transport + StateBroadcast> World<T> {
    /// Counts one refusal; whether it is among the first of the episode (logged loudly).
    pub(super) fn count_refusal(&mut self) -> bool {
        self.refused += 1;
        self.refused_now += 1;
        self.refused_now <= LOUD_REFUSALS
    }

    /// Logs how many requests were refused in episode `episode` (`None`: since the last
    /// episode, outside any) and starts counting afresh.
    pub(super) fn summarize_refusals(&mut self, episode: Option<u32>) {
        if self.refused_now > 0 {
            match episode {
                Some(episode) => tracing::warn!(
                    episode,
                    refused = self.refused_now,
                    total = self.refused,
                    "requests refused in this episode"
                ),
                None => tracing::warn!(
                    refused = self.refused_now,
                    total = self.refused,
                    "requests refused between episodes"
                ),
            }
        }
        self.refused_now = 0;
    }

    /// Whether hot frame `f` (just received from `sender`) was sent by the agent of the
    /// module it names. The transport reports the sender (the peer the sending endpoint
    /// was opened as, see [`shared::transport::Received`]); a frame in another module's
    /// name is refused and counted, whatever else it says.
    pub(super) fn sent_by_its_module(&mut self, sender: Peer, f: &HotFrame) -> bool {
        if sender == Peer::Agent(f.module) {
            return true;
        }
        refuse!(
            self,
            sender = %sender,
            module = f.module,
            kind = f.kind,
            episode = f.episode,
            step = f.step,
            "frame in another module's name refused (its sender is not that module's agent)"
        );
        false
    }

    /// Whether the control message just received from `sender` came from the
    /// coordinator. Agents may send control messages to the world (the routing allows
    /// it) but the world takes orders from the coordinator only: anything else is
    /// refused and counted (before decoding, so an agent's garbage cannot stop the world
    /// either).
    pub(super) fn sent_by_the_coordinator(&mut self, sender: Peer) -> bool {
        if sender == Peer::Coordinator {
            return true;
        }
        refuse!(
            self,
            sender = %sender,
            "control message not from the coordinator refused"
        );
        false
    }
}
