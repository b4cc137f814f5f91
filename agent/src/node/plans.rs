//! The agent's side of planned synchronous rounds (`world::server::RoundProtocol::Plans`):
//! told what the module sees from a round on (`Look`), the agent draws the uniforms of the
//! rounds to come (one per round, in round order, as the turn-by-turn protocol draws them
//! at each turn) and answers with the action of each round under that view (`Plan`). The
//! world takes a round's action at the module's turn if the module still sees the same,
//! and looks again otherwise: the agent then chooses again for the rounds from there with
//! the draws it already made. The episode's counters are each round's final choice, so
//! the stream, the choices and the counters are the turn-by-turn protocol's.
//!
//! The first look of an episode (and the first after the last table ran out) is answered
//! with a table instead: the plans of every view the module has seen in the run (the most
//! frequent ones if they are too many, [`TABLE_MAX_ACTIONS`]) and of the looked-at view,
//! for up to [`TABLE_ROUNDS`] rounds. The world then looks again only at a view the agent
//! never saw, and tells the agent at the episode's end which view it had at each round
//! (`EpisodeEnd::views`): the agent counts, for each round, its choice under that view
//! with that round's draw. Learning by agreement (whose episode ends without an
//! `EpisodeEnd`) plans view by view.

use super::{Agent, AgentError};
use shared::config::Learning;
use shared::messages::agent_to_world::{AgentToWorld, Plan, Table};
use shared::messages::{encode, Direction, NO_TURN, PLAN_ROUNDS, TABLE_MAX_ACTIONS, TABLE_ROUNDS};
use shared::transport::{Peer, Transport};

/// The episode's draws and choices so far.
#[derive(Clone, Debug, Default)]
pub(super) struct Plans {
    /// The uniform draw of each round drawn so far.
    draws: Vec<f64>,
    /// Each planned round's (observation, action); `None`: a round without a turn.
    chosen: Vec<Option<(u32, u8)>>,
    /// The first round the episode's last table does not cover (0: no table yet).
    table_end: u32,
}

/// How often the module saw each view over the run (its turns), for its tables.
#[derive(Clone, Debug, Default)]
pub(super) struct Seen {
    turns: Vec<u32>,
}

impl Seen {
    fn saw(&mut self, view: u32) {
        let v = view as usize;
        if self.turns.len() <= v {
            self.turns.resize(v + 1, 0);
        }
        self.turns[v] = self.turns[v].saturating_add(1);
    }

    /// The views of a table of `rounds` rounds: `now` and the views seen, the most often
    /// seen first if not all fit (ties to the lower view), in increasing order.
    fn table_views(&self, now: u32, rounds: u32) -> Vec<u16> {
        let room = (TABLE_MAX_ACTIONS / rounds.max(1) as usize).max(1);
        let mut views: Vec<u32> = (0..self.turns.len() as u32)
            .filter(|&v| v != now && self.turns[v as usize] > 0)
            .collect();
        if views.len() >= room {
            views.sort_by_key(|&v| (std::cmp::Reverse(self.turns[v as usize]), v));
            views.truncate(room - 1);
        }
        views.push(now);
        views.sort_unstable();
        // Views are below the observation count, which is below 2^16.
        views.into_iter().map(|v| v as u16).collect()
    }
}

impl<T: Transport> Agent<T> {
    /// From round `step` of `episode` on the module sees `observation`: the plan of the
    /// rounds to come, drawn and chosen, to the world.
    pub(super) fn on_look(
        &mut self,
        episode: u32,
        step: u32,
        observation: u32,
        beta: f64,
    ) -> Result<(), AgentError> {
        if self.episode != Some(episode) {
            self.plans = Plans::default();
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
        let tables = self.cfg.learning != Learning::Agreement && step >= self.plans.table_end;
        let rounds = if tables { TABLE_ROUNDS } else { PLAN_ROUNDS };
        let end = (step + rounds).min(steps) as usize;
        let p = &mut self.plans;
        if p.draws.len() < step as usize {
            // Rounds without a turn (the module was inert): they draw nothing.
            tracing::warn!(module = self.me, step, "a look after rounds without a turn");
            p.draws.resize(step as usize, f64::NAN);
        }
        while p.draws.len() < end {
            p.draws.push(shared::rng::unit(&mut self.rng));
        }
        p.chosen.resize(end.max(p.chosen.len()), None);
        let draws = &p.draws[step as usize..end];
        let mut actions = Vec::with_capacity(draws.len());
        for (k, &u) in draws.iter().enumerate() {
            let a = self.learner.choose(observation, u) as u8;
            p.chosen[step as usize + k] = Some((observation, a));
            actions.push(a);
        }
        self.seen.saw(observation);
        if tables {
            return self.send_table(episode, step, observation, end as u32);
        }
        // An action set has at most 11 actions: a plan always packs.
        let plan = Plan::new(&actions).expect("actions below 16");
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
        let views = self.seen.table_views(now, rounds);
        let draws = &self.plans.draws[from as usize..end as usize];
        let mut actions = Vec::with_capacity(views.len() * draws.len());
        for &v in &views {
            self.learner.choose_all(u32::from(v), draws, &mut actions);
        }
        self.plans.table_end = end;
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

    /// Counts each round's choice under the view the world reports for it (planned rounds
    /// with tables), in place of the choices of the looks.
    pub(super) fn settle_played(&mut self, views: &[u16]) {
        let obs = self.cfg.observation.count();
        let draws = std::mem::take(&mut self.plans.draws);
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
            self.seen.saw(u32::from(v));
        }
        self.plans.chosen.clear();
    }

    /// Counts each planned round's final choice (before the episode's counters are read).
    pub(super) fn settle_plans(&mut self) {
        for (o, a) in std::mem::take(&mut self.plans.chosen).into_iter().flatten() {
            self.learner.record(o, usize::from(a));
        }
        self.plans.draws.clear();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_table_holds_the_views_seen_most_often_and_the_one_looked_at() {
        let mut s = Seen::default();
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
    }
}
