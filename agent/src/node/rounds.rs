//! The agent's side of a synchronous episode (`world::server` module docs): told what the
//! module sees from a round on (`Look`: the view, the rounds a plan may cover, whether a
//! table may answer), the agent draws the uniforms of the rounds to come (one per round,
//! in round order, as the engine draws one at each turn) and answers with the action of
//! each round under that view (`Plan`). The world takes a round's action at the module's
//! turn if the module still sees the same, and looks again otherwise: the agent then
//! chooses again for the rounds from there with the draws it already made. The episode's
//! counters are each round's final choice, so the stream, the choices and the counters
//! are the engine's. With a horizon of one round (`--rounds turns`) a look is a turn: one
//! draw, one choice, a one-action plan.
//!
//! A look that allows tables, the episode's first (and the first after the last table ran
//! out), is answered with a table instead: the plans of every view the module has seen in
//! the run (the most frequent ones if they are too many, [`TABLE_MAX_ACTIONS`]) and of the
//! looked-at view, for up to [`TABLE_ROUNDS`] rounds. The world then looks again only at a
//! view the agent never saw, and tells the agent at the episode's end which view it had at
//! each round (`Played`, straight from the world): the agent counts, for each round, its
//! choice under that view with that round's draw. A pooled learner then sends its
//! counters (no `EpisodeEnd` comes to it); an independent one, which learns from the
//! reward, does so once both the `Played` and the coordinator's `EpisodeEnd` are there
//! (in either order: no order holds between two senders). Learning by agreement (whose
//! episode ends without an `EpisodeEnd`) plans view by view: the world allows it no table.

use super::{Agent, AgentError};
use shared::config::Learning;
use shared::messages::agent_to_world::{AgentToWorld, Plan, Table};
use shared::messages::world_to_agent::Played;
use shared::messages::{decode, encode, Direction, NO_TURN, TABLE_MAX_ACTIONS, TABLE_ROUNDS};
use shared::transport::{Peer, Transport};

/// The agent's round state: the episode's draws and choices so far, and the views the
/// module saw over the run.
#[derive(Clone, Debug, Default)]
pub(super) struct Rounds {
    /// The uniform draw of each round drawn so far.
    draws: Vec<f64>,
    /// Each planned round's (observation, action); `None`: a round without a turn.
    chosen: Vec<Option<(u32, u8)>>,
    /// The first round the episode's last table does not cover (0: no table yet).
    table_end: u32,
    /// How often the module saw each view over the run (its turns), for its tables.
    seen: Vec<u32>,
    /// The last episode in which the agent sent a table (the world then reports its views).
    tabled_in: Option<u32>,
    /// The world's report of the views played, come before the coordinator's `EpisodeEnd`.
    played: Option<Played>,
    /// The coordinator's `EpisodeEnd` (episode, reward), come before the world's report.
    end_due: Option<(u32, f64)>,
}

impl Rounds {
    /// A new episode: its draws and choices start afresh (the views seen stay).
    fn begin_episode(&mut self) {
        self.draws.clear();
        self.chosen.clear();
        self.table_end = 0;
    }

    fn saw(&mut self, view: u32) {
        let v = view as usize;
        if self.seen.len() <= v {
            self.seen.resize(v + 1, 0);
        }
        self.seen[v] = self.seen[v].saturating_add(1);
    }

    /// The views of a table of `rounds` rounds: `now` and the views seen, the most often
    /// seen first if not all fit (ties to the lower view), in increasing order.
    fn table_views(&self, now: u32, rounds: u32) -> Vec<u16> {
        let room = (TABLE_MAX_ACTIONS / rounds.max(1) as usize).max(1);
        let mut views: Vec<u32> = (0..self.seen.len() as u32)
            .filter(|&v| v != now && self.seen[v as usize] > 0)
            .collect();
        if views.len() >= room {
            views.sort_by_key(|&v| (std::cmp::Reverse(self.seen[v as usize]), v));
            views.truncate(room - 1);
        }
        views.push(now);
        views.sort_unstable();
        // Views are below the observation count, which is below 2^16.
        views.into_iter().map(|v| v as u16).collect()
    }
}

impl<T: Transport> Agent<T> {
    /// From round `step` of `episode` on the module sees `observation`: the plan of up to
    /// `horizon` rounds (or, if `tables`, the table) of the rounds to come, drawn and
    /// chosen, to the world.
    pub(super) fn on_look(
        &mut self,
        episode: u32,
        step: u32,
        observation: u32,
        beta: f64,
        horizon: u32,
        tables: bool,
    ) -> Result<(), AgentError> {
        if self.episode != Some(episode) {
            self.rounds.begin_episode();
            self.learner.begin_episode(beta);
            self.episode = Some(episode);
        }
        let steps = self.cfg.steps;
        if step >= steps {
            tracing::warn!(
                module = self.me,
                step,
                "a look past the episode's rounds; ignored"
            );
            return Ok(());
        }
        let tables = tables && step >= self.rounds.table_end;
        let rounds = if tables { TABLE_ROUNDS } else { horizon };
        let end = (step + rounds).min(steps) as usize;
        let r = &mut self.rounds;
        if r.draws.len() < step as usize {
            // Rounds without a turn (the module was inert): they draw nothing.
            tracing::warn!(module = self.me, step, "a look after rounds without a turn");
            r.draws.resize(step as usize, f64::NAN);
        }
        while r.draws.len() < end {
            r.draws.push(shared::rng::unit(&mut self.rng));
        }
        r.chosen.resize(end.max(r.chosen.len()), None);
        let draws = &r.draws[step as usize..end];
        let mut actions = Vec::with_capacity(draws.len());
        for (k, &u) in draws.iter().enumerate() {
            let a = self.learner.choose(observation, u) as u8;
            r.chosen[step as usize + k] = Some((observation, a));
            actions.push(a);
        }
        r.saw(observation);
        if tables {
            return self.send_table(episode, step, observation, end as u32);
        }
        // An action set has at most 11 actions and the horizon is at most PLAN_ROUNDS:
        // a plan always packs.
        let plan = Plan::new(&actions).expect("at most PLAN_ROUNDS actions below 16");
        let reply = AgentToWorld::Plan {
            module: self.me,
            episode,
            step,
            plan,
        };
        Ok(self.t.send_hot(Peer::World, &reply.encode())?)
    }

    /// The table of every view the module saw (and `now`) for rounds `from..end`.
    fn send_table(
        &mut self,
        episode: u32,
        from: u32,
        now: u32,
        end: u32,
    ) -> Result<(), AgentError> {
        let rounds = end - from;
        let views = self.rounds.table_views(now, rounds);
        let draws = &self.rounds.draws[from as usize..end as usize];
        let mut actions = Vec::with_capacity(views.len() * draws.len());
        for &v in &views {
            self.learner.choose_all(u32::from(v), draws, &mut actions);
        }
        self.rounds.table_end = end;
        self.rounds.tabled_in = Some(episode);
        let table = Table {
            module: self.me,
            episode,
            from,
            rounds,
            views,
            actions,
        };
        let bytes = encode(Direction::AgentToWorld, &table);
        Ok(self.t.send_ctrl(Peer::World, &bytes)?)
    }

    /// Episode `episode` ended with `reward` (the coordinator's `EpisodeEnd`): its turns
    /// are counted and learnt from now, or, after a table, once the world's `Played` is
    /// here too (an independent learner; a pooled one hears no `EpisodeEnd` after a table,
    /// its episode ended at `Played`).
    pub(super) fn on_episode_end(&mut self, episode: u32, reward: f64) -> Result<(), AgentError> {
        if self.rounds.tabled_in != Some(episode) {
            self.settle_rounds();
            return self.learn(episode, reward);
        }
        if self.cfg.learning == Learning::Pooled {
            // The world's `Played` ends a pooled learner's episode: its counters went then.
            tracing::warn!(
                module = self.me,
                episode,
                "an EpisodeEnd after a table; ignored"
            );
            return Ok(());
        }
        match self.rounds.played.take() {
            Some(p) if p.episode == episode => {
                self.settle_played(&p.views);
                self.learn(episode, reward)
            }
            _ => {
                self.rounds.end_due = Some((episode, reward));
                Ok(())
            }
        }
    }

    /// The world's report of the views played (control, from `from`): a pooled learner
    /// counts and sends its counters now; an independent one keeps it for the episode's
    /// end, or takes it now if its `EpisodeEnd` came first.
    pub(super) fn on_played(&mut self, from: Peer, bytes: &[u8]) -> Result<(), AgentError> {
        let p = match decode::<Played>(Direction::WorldToAgent, bytes) {
            Ok(p) if from == Peer::World && p.module == self.me => p,
            other => {
                let error = other.err().map(|e| e.to_string());
                tracing::warn!(module = self.me, %from, ?error, "a report of views not the world's to this module; ignored");
                return Ok(());
            }
        };
        if self.cfg.learning == Learning::Pooled {
            if self.rounds.tabled_in != Some(p.episode) {
                tracing::warn!(
                    module = self.me,
                    episode = p.episode,
                    "a report of views without a table; ignored"
                );
                return Ok(());
            }
            self.settle_played(&p.views);
            return self.send_counts(p.episode);
        }
        match self.rounds.end_due {
            Some((episode, reward)) if episode == p.episode => {
                self.rounds.end_due = None;
                self.settle_played(&p.views);
                self.learn(episode, reward)
            }
            _ => {
                self.rounds.played = Some(p);
                Ok(())
            }
        }
    }

    /// Counts each round's choice under the view the world reports for it (rounds with
    /// tables), in place of the choices of the looks.
    fn settle_played(&mut self, views: &[u16]) {
        let obs = self.cfg.observation.count();
        let draws = std::mem::take(&mut self.rounds.draws);
        for (r, &v) in views.iter().enumerate() {
            if v == NO_TURN {
                continue;
            }
            let Some(&u) = draws.get(r).filter(|u| !u.is_nan() && usize::from(v) < obs) else {
                tracing::warn!(
                    module = self.me,
                    round = r,
                    view = v,
                    "a reported turn without its draw; not counted"
                );
                continue;
            };
            let a = self.learner.choose(u32::from(v), u);
            self.learner.record(u32::from(v), a);
            self.rounds.saw(u32::from(v));
        }
        self.rounds.chosen.clear();
    }

    /// Counts each round's final choice, the looks' (before the episode's counters are
    /// read, when no view report comes).
    pub(super) fn settle_rounds(&mut self) {
        for (o, a) in std::mem::take(&mut self.rounds.chosen)
            .into_iter()
            .flatten()
        {
            self.learner.record(o, usize::from(a));
        }
        self.rounds.draws.clear();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared::messages::agent_to_coordinator::AgentToCoordinator;
    use shared::messages::coordinator_to_agent::WireCounts;

    /// One episode of one module learning `learning` in planned rounds with a table, the
    /// world reporting `views`; with `played_first` its `Played` comes before the
    /// coordinator's `EpisodeEnd`, else after it (and after a report in the world's name
    /// from the coordinator, which the agent ignores). What the agent then sends.
    fn one_tabled_episode(
        learning: Learning,
        played_first: bool,
        views: &[u16],
    ) -> AgentToCoordinator {
        use super::super::AgentOptions;
        use shared::config::RunConfig;
        use shared::messages::coordinator_to_agent::CoordinatorToAgent;
        use shared::messages::world_to_agent::WorldToAgent;
        use shared::messages::PLAN_ROUNDS;
        use shared::transport::{Incoming, MemoryHub, MemoryTransport};
        use std::time::Duration;

        let mut cfg = RunConfig::default();
        cfg.steps = 4;
        cfg.learning = learning;
        let layout = shared::messages::layout_for("played", 1, &cfg);
        let hub = MemoryHub::new(&layout).unwrap();
        let (mut world, mut coord) = (
            hub.endpoint(Peer::World).unwrap(),
            hub.endpoint(Peer::Coordinator).unwrap(),
        );
        let policy = crate::init::initial_policy(&cfg).unwrap();
        let me = hub.endpoint(Peer::Agent(0)).unwrap();
        let agent = Agent::new(me, cfg, 0, policy, AgentOptions::default());
        let run = std::thread::spawn(move || agent.run());
        let next = |t: &mut MemoryTransport| match t.recv(Duration::from_millis(300)).unwrap() {
            Some(r) => match r.msg {
                Incoming::Ctrl(b) => Some(b),
                Incoming::Hot(f) => panic!("a frame {f:?}"),
            },
            None => None,
        };
        let hello: AgentToCoordinator =
            decode(Direction::AgentToCoordinator, &next(&mut coord).unwrap()).unwrap();
        assert!(matches!(hello, AgentToCoordinator::Hello { module: 0, .. }));
        let look = WorldToAgent::Look {
            module: 0,
            episode: 0,
            step: 0,
            observation: 5,
            beta: 1.0,
            horizon: PLAN_ROUNDS,
            tables: true,
        };
        world.send_hot(Peer::Agent(0), &look.encode()).unwrap();
        let table: Table = decode(Direction::AgentToWorld, &next(&mut world).unwrap()).unwrap();
        assert_eq!((table.from, table.rounds), (0, 4));

        let played = Played {
            module: 0,
            episode: 0,
            views: views.to_vec(),
        };
        let played = encode(Direction::WorldToAgent, &played);
        let end = CoordinatorToAgent::EpisodeEnd {
            episode: 0,
            reward: 2.0,
        };
        let end = encode(Direction::CoordinatorToAgent, &end);
        if played_first {
            world.send_ctrl(Peer::Agent(0), &played).unwrap();
            coord.send_ctrl(Peer::Agent(0), &end).unwrap();
        } else {
            coord.send_ctrl(Peer::Agent(0), &end).unwrap();
            coord.send_ctrl(Peer::Agent(0), &played).unwrap();
            assert_eq!(
                next(&mut coord),
                None,
                "no update before the world's report"
            );
            world.send_ctrl(Peer::Agent(0), &played).unwrap();
        }
        let sent = decode(Direction::AgentToCoordinator, &next(&mut coord).unwrap()).unwrap();
        let stop = encode(Direction::CoordinatorToAgent, &CoordinatorToAgent::Shutdown);
        coord.send_ctrl(Peer::Agent(0), &stop).unwrap();
        run.join().unwrap().unwrap();
        sent
    }

    fn counts(m: AgentToCoordinator) -> WireCounts {
        match m {
            AgentToCoordinator::Counts { counts, .. } => counts,
            other => panic!("not the episode's counters: {other:?}"),
        }
    }

    fn checksum(m: AgentToCoordinator) -> u64 {
        match m {
            AgentToCoordinator::Updated { checksum, .. } => checksum,
            other => panic!("not an update: {other:?}"),
        }
    }

    #[test]
    fn the_views_played_and_the_episode_end_are_taken_in_either_order() {
        let views = [5, 5, NO_TURN, 5];
        // Pooled: the world's report alone ends the episode (an EpisodeEnd is ignored).
        let first = counts(one_tabled_episode(Learning::Pooled, true, &views));
        assert_eq!(
            first,
            counts(one_tabled_episode(Learning::Pooled, false, &views))
        );
        assert_eq!(first.obs, [5]);
        assert_eq!(
            first.counts.iter().sum::<u32>(),
            3,
            "the three turns reported"
        );
        let none = counts(one_tabled_episode(Learning::Pooled, true, &[NO_TURN; 4]));
        assert_eq!(
            none.counts.iter().sum::<u32>(),
            0,
            "no turn reported, none counted"
        );
        // Independent: the update needs both, in either order.
        let independent = |first, views: &[u16]| {
            checksum(one_tabled_episode(Learning::Independent, first, views))
        };
        assert_eq!(independent(true, &views), independent(false, &views));
        assert_ne!(independent(true, &views), independent(true, &[NO_TURN; 4]));
    }

    #[test]
    fn a_table_holds_the_views_seen_most_often_and_the_one_looked_at() {
        let mut s = Rounds::default();
        for (v, n) in [(5, 3), (9, 1), (2, 7), (40, 2)] {
            for _ in 0..n {
                s.saw(v);
            }
        }
        assert_eq!(s.table_views(11, 50), vec![2, 5, 9, 11, 40]);
        assert_eq!(
            s.table_views(9, 50),
            vec![2, 5, 9, 40],
            "the looked-at view once"
        );
        // room for three views of this many rounds: the look's and the two most seen
        let rounds = (TABLE_MAX_ACTIONS / 3) as u32;
        assert_eq!(s.table_views(11, rounds), vec![2, 5, 11]);
        assert_eq!(s.table_views(40, rounds), vec![2, 5, 40]);
        // a new episode keeps the views seen
        s.begin_episode();
        assert_eq!(s.table_views(11, 50), vec![2, 5, 9, 11, 40]);
    }
}
