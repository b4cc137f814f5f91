//! The learning messages of each episode, by who sent them (`messages.csv`): the
//! coordinator's (an episode's reward, the pooled sum), the agents' counters to the
//! coordinator (pooled learning) and the agents' agreement messages to each other
//! (learning by agreement, as the agents report them in `Agreed`). In learning by
//! agreement the coordinator sends none. Beside them, the world's looks (synchronous) and
//! how many of them came while a plan still covered the round (the module's view changed).

use anyhow::Result;
use learning::output::RunDir;

pub const MESSAGES_HEADER: &str =
    "episode,coordinator_learning,agents_to_coordinator_counts,agent_to_agent,agent_to_agent_bytes,turn_frames,rechecks";

/// One episode's learning messages.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct EpisodeTraffic {
    pub episode: u32,
    /// Messages carrying a reward or counters the coordinator sent (`EpisodeEnd`,
    /// `PooledUpdate`, one per living agent each).
    pub coordinator_learning: u64,
    /// `Counts` the agents sent the coordinator.
    pub counts_to_coordinator: u64,
    /// Agreement messages the agents sent each other, and their bytes.
    pub agent_to_agent: u64,
    pub agent_to_agent_bytes: u64,
    /// Looks the world sent agents (synchronous), and the looks at a module whose plan
    /// still covered the round (`EpisodeDone`).
    pub turn_frames: u64,
    pub rechecks: u64,
}

impl EpisodeTraffic {
    fn row(&self) -> String {
        format!(
            "{},{},{},{},{},{},{}",
            self.episode,
            self.coordinator_learning,
            self.counts_to_coordinator,
            self.agent_to_agent,
            self.agent_to_agent_bytes,
            self.turn_frames,
            self.rechecks
        )
    }
}

/// The run's learning messages so far.
#[derive(Clone, Debug, Default)]
pub struct Traffic {
    pub rows: Vec<EpisodeTraffic>,
}

impl Traffic {
    pub fn record(&mut self, t: EpisodeTraffic) {
        tracing::debug!(
            episode = t.episode,
            coordinator = t.coordinator_learning,
            counts = t.counts_to_coordinator,
            agent_to_agent = t.agent_to_agent,
            bytes = t.agent_to_agent_bytes,
            "learning messages"
        );
        self.rows.push(t);
    }

    /// Writes `messages.csv` (atomically): the rows of an earlier part of the run (a
    /// resumed run's file) before this part's first episode, then this part's.
    pub fn write(&self, dir: &RunDir) -> Result<()> {
        let Some(first) = self.rows.first().map(|r| r.episode) else {
            return Ok(());
        };
        let mut text = String::from(MESSAGES_HEADER);
        text.push('\n');
        if let Ok(old) = std::fs::read_to_string(dir.path("messages.csv")) {
            for line in old.lines().skip(1) {
                let e = line.split(',').next().and_then(|e| e.parse::<u32>().ok());
                if e.is_some_and(|e| e < first) {
                    text.push_str(line);
                    text.push('\n');
                }
            }
        }
        for r in &self.rows {
            text.push_str(&r.row());
            text.push('\n');
        }
        let (n, c, a) = self.rows.iter().fold((0u64, 0u64, 0u64), |s, r| {
            (
                s.0 + 1,
                s.1 + r.coordinator_learning,
                s.2 + r.agent_to_agent,
            )
        });
        tracing::info!(
            episodes = n,
            coordinator_learning = c,
            agent_to_agent = a,
            "learning messages of the run (messages.csv)"
        );
        dir.write("messages.csv", text.as_bytes())
    }
}
