//! The learning messages of each episode, by who sent them (`messages.csv`): the
//! coordinator's (an episode's reward, the pooled sum), the agents' counters to the
//! coordinator (pooled learning) and the agents' agreement messages to each other
//! (learning by agreement, as the agents report them in `Agreed`). In learning by
//! agreement the coordinator sends none. Beside them, the world's looks (synchronous) and
//! how many of them came while a plan still covered the round (the module's view changed).

use anyhow::Result;
use learning::output::RunDir;
use learning::table;
use serde::Serialize;

/// `messages.csv`'s header: the fields of [`EpisodeTraffic`].
pub const MESSAGES_HEADER: &str =
    "episode,coordinator_learning,agents_to_coordinator_counts,agent_to_agent,agent_to_agent_bytes,turn_frames,rechecks";

/// One episode's learning messages: a row of `messages.csv`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct EpisodeTraffic {
    pub episode: u32,
    /// Messages carrying a reward or counters the coordinator sent (`EpisodeEnd`,
    /// `PooledUpdate`, one per living agent each).
    pub coordinator_learning: u64,
    /// `Counts` the agents sent the coordinator.
    #[serde(rename = "agents_to_coordinator_counts")]
    pub counts_to_coordinator: u64,
    /// Agreement messages the agents sent each other, and their bytes.
    pub agent_to_agent: u64,
    pub agent_to_agent_bytes: u64,
    /// Looks the world sent agents (synchronous), and the looks at a module whose plan
    /// still covered the round (`EpisodeDone`).
    pub turn_frames: u64,
    pub rechecks: u64,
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
        // Flexible: an earlier part's rows are copied as they are.
        let mut w = csv::WriterBuilder::new()
            .has_headers(false)
            .flexible(true)
            .from_writer(Vec::new());
        w.write_record(&table::header::<EpisodeTraffic>()?)?;
        if let Ok(old) = std::fs::read(dir.path("messages.csv")) {
            let mut rdr = csv::ReaderBuilder::new()
                .flexible(true)
                .from_reader(&old[..]);
            for rec in rdr.records().flatten() {
                let e = rec.get(0).and_then(|e| e.parse::<u32>().ok());
                if e.is_some_and(|e| e < first) {
                    w.write_record(&rec)?;
                }
            }
        }
        for r in &self.rows {
            w.serialize(r)?;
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
        dir.write("messages.csv", &table::finish(w)?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_header_is_the_rows_fields() {
        let h = table::header::<EpisodeTraffic>().expect("header");
        assert_eq!(h.iter().collect::<Vec<_>>().join(","), MESSAGES_HEADER);
    }

    #[test]
    fn an_earlier_parts_rows_stay_before_this_parts() {
        let d = std::env::temp_dir().join(format!("srmr-traffic-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        let dir = RunDir::create(&d).expect("dir");
        let old = format!("{MESSAGES_HEADER}\n0,1,2,3,4,5,6\n1,1,1,1,1,1,1\n2,9,9,9,9,9,9\n");
        dir.write("messages.csv", old.as_bytes()).expect("write");
        let mut t = Traffic::default();
        for episode in [2, 3] {
            t.record(EpisodeTraffic {
                episode,
                coordinator_learning: 7,
                ..EpisodeTraffic::default()
            });
        }
        t.write(&dir).expect("write");
        let text = std::fs::read_to_string(dir.path("messages.csv")).expect("read");
        assert_eq!(
            text,
            format!(
                "{MESSAGES_HEADER}\n0,1,2,3,4,5,6\n1,1,1,1,1,1,1\n2,7,0,0,0,0,0\n3,7,0,0,0,0,0\n"
            )
        );
        let _ = std::fs::remove_dir_all(&d);
    }
}
