//! The synchronous episode in planned rounds: at a module's first turn the world tells it
//! what it sees (`Look`) and the agent answers with its actions for the rounds to come,
//! each drawn with that round's uniform: for that view alone (`Plan`, a hot frame, up to
//! [`PLAN_ROUNDS`]) or for every view it knows (`Table`, a control message, up to
//! [`TABLE_ROUNDS`]). At each later turn the world takes the round's planned action for
//! what the module sees now, if it holds a plan of that view covering the round, and looks
//! again otherwise. The turns, the draws, the counters and the curve are those of the
//! turn-by-turn protocol (`sync.rs`), draw for draw; a module's agent is woken only when
//! it sees a view it has no plan for. With tables, the world reports each module's view at
//! each round with the episode's end (`EpisodeDone::views`), so that the agent counts the
//! plans that were played.

use super::sync::TurnEnd;
use super::{World, WorldError};
use crate::episode::Turn;
use shared::messages::agent_to_world::{AgentToWorld, Plan, Table};
use shared::messages::world_to_agent::WorldToAgent;
use shared::messages::{decode, direction_of, Direction, NO_TURN, PLAN_ROUNDS, TABLE_ROUNDS};
use shared::transport::{Incoming, Peer, StateBroadcast, Transport};

/// Every module's plans, and the episode's views.
#[derive(Clone, Debug, Default)]
pub(super) struct PlanBook {
    books: Vec<Book>,
    /// The look awaiting its answer: (module, round, view).
    awaiting: Option<(u32, u32, u16)>,
    /// The answer that came.
    answer: Option<Answer>,
    /// Each module's view at each round, module by module (`NO_TURN`: no turn).
    views: Vec<u16>,
    /// Whether a table was taken this episode (the views are then reported).
    tabled: bool,
}

#[derive(Clone, Debug)]
enum Answer {
    Plan(Plan),
    Table(Table),
}

/// One module's plans, by view.
#[derive(Clone, Debug, Default)]
struct Book {
    /// Sorted by view.
    entries: Vec<Entry>,
    actions: Vec<u8>,
    /// Whether the plans came with a table this episode. Without one the agent counts the
    /// choices of its looks (no view report), so a look's plan replaces every other.
    tabled: bool,
}

/// The plan of one view: the rounds `from..from + len`, its actions at `at..at + len`.
#[derive(Clone, Copy, Debug)]
struct Entry {
    view: u16,
    from: u32,
    len: u32,
    at: u32,
}

impl Book {
    fn clear(&mut self) {
        self.entries.clear();
        self.actions.clear();
        self.tabled = false;
    }

    /// The planned action of round `step` under `view`, if a plan covers it.
    fn action(&self, view: u16, step: u32) -> Option<u8> {
        let i = self.entries.binary_search_by_key(&view, |e| e.view).ok()?;
        let e = self.entries[i];
        let k = step.checked_sub(e.from).filter(|&k| k < e.len)?;
        self.actions.get((e.at + k) as usize).copied()
    }

    /// Whether some plan still covers round `step` (a look then means a new view).
    fn covers(&self, step: u32) -> bool {
        self.entries
            .iter()
            .any(|e| step >= e.from && step - e.from < e.len)
    }

    /// Takes `actions` as the plan of `view` from round `from` (in place of its old one;
    /// in place of all, without a table).
    fn put(&mut self, view: u16, from: u32, actions: &[u8]) {
        if !self.tabled {
            self.clear();
        }
        let entry = Entry {
            view,
            from,
            len: actions.len() as u32,
            at: self.actions.len() as u32,
        };
        self.actions.extend_from_slice(actions);
        match self.entries.binary_search_by_key(&view, |e| e.view) {
            Ok(i) => self.entries[i] = entry,
            Err(i) => self.entries.insert(i, entry),
        }
    }

    /// Takes a table in place of every plan held.
    fn take_table(&mut self, t: &Table) {
        self.clear();
        self.actions.extend_from_slice(&t.actions);
        self.entries
            .extend(t.views.iter().enumerate().map(|(i, &view)| Entry {
                view,
                from: t.from,
                len: t.rounds,
                at: i as u32 * t.rounds,
            }));
        self.tabled = true;
    }
}

impl<T: Transport + StateBroadcast> World<T> {
    /// One synchronous episode in planned rounds (see the module docs).
    pub(super) fn run_planned(&mut self, episode: u32, beta: f64) -> Result<(), WorldError> {
        self.core.begin();
        let n = self.core.modules() as usize;
        let steps = self.cfg.steps as usize;
        let p = &mut self.plans;
        p.books.resize_with(n.max(p.books.len()), Book::default);
        p.books.iter_mut().for_each(Book::clear);
        p.views.clear();
        p.views.resize(n * steps, NO_TURN);
        p.tabled = false;
        loop {
            match self.core.next_turn() {
                Turn::Act { module: id, step } => {
                    // Every observation model has fewer than 2^16 views.
                    let now = self.core.observe(id) as u16;
                    let book = &self.plans.books[id as usize];
                    let action = match book.action(now, step) {
                        Some(a) => a,
                        None => {
                            if book.covers(step) {
                                self.round_stats.rechecks += 1;
                            }
                            if !self.look(id, episode, step, now, beta)? {
                                self.plans.books[id as usize].clear();
                                continue;
                            }
                            match self.plans.books[id as usize].action(now, step) {
                                Some(a) => a,
                                // A taken answer always plans the looked-at view.
                                None => continue,
                            }
                        }
                    };
                    self.plans.views[id as usize * steps + step as usize] = now;
                    self.core.apply(id, usize::from(action));
                    self.round_stats.turns += 1;
                }
                Turn::RoundEnd { step } => {
                    self.round_stats.rounds += 1;
                    // Most turns wait for no message: what came meanwhile (the
                    // coordinator's orders, strays) is taken once a round.
                    self.take_pending(episode, step)?;
                    self.publish(episode, step)
                }
                Turn::EpisodeEnd => return Ok(()),
            }
        }
    }

    /// The views of the episode just played, if the agents need them (a table was taken).
    pub(super) fn played_views(&mut self) -> Vec<u16> {
        if std::mem::take(&mut self.plans.tabled) {
            std::mem::take(&mut self.plans.views)
        } else {
            Vec::new()
        }
    }

    /// Tells module `id` what it sees from round `step` on and waits for its plan or its
    /// table, which its book then holds; `false` if it became inert.
    fn look(
        &mut self,
        id: u32,
        episode: u32,
        step: u32,
        observation: u16,
        beta: f64,
    ) -> Result<bool, WorldError> {
        let msg = WorldToAgent::Look {
            module: id,
            episode,
            step,
            observation: u32::from(observation),
            beta,
        };
        if !self.send_to_agent(id, episode, &msg)? {
            return Ok(false);
        }
        self.round_stats.frames += 1;
        self.plans.awaiting = Some((id, step, observation));
        self.plans.answer = None;
        let end = self.await_plan(id, episode, step);
        self.plans.awaiting = None;
        let answer = self.plans.answer.take();
        if end? != TurnEnd::Planned {
            return Ok(false);
        }
        let book = &mut self.plans.books[id as usize];
        match answer {
            Some(Answer::Plan(plan)) => book.put(observation, step, plan.as_slice()),
            Some(Answer::Table(t)) => {
                book.take_table(&t);
                self.plans.tabled = true;
            }
            None => return Ok(false),
        }
        Ok(true)
    }

    fn await_plan(&mut self, id: u32, episode: u32, step: u32) -> Result<TurnEnd, WorldError> {
        self.await_turn(id, episode, step, |w, msg| {
            w.take_plan_message(msg, episode, Some(id))
        })
    }

    /// Every message already in the inbox at a round's end.
    fn take_pending(&mut self, episode: u32, _step: u32) -> Result<(), WorldError> {
        while let Some(msg) = self.t.try_recv()? {
            self.take_plan_message(msg, episode, None)?;
        }
        Ok(())
    }

    /// One message in a planned episode: the awaited plan (`Acted`), the news that the
    /// awaited module `awaited` is inert (`Inert`), a module made inert (its plan
    /// dropped), or anything else refused and counted.
    fn take_plan_message(
        &mut self,
        msg: Incoming,
        episode: u32,
        awaited: Option<u32>,
    ) -> Result<TurnEnd, WorldError> {
        match msg {
            Incoming::Hot(f) if !self.sent_by_its_module(&f) => {}
            Incoming::Hot(f) => match AgentToWorld::decode(&f, self.cfg.actions.count()) {
                Ok(AgentToWorld::Plan {
                    module,
                    episode: e,
                    step,
                    plan,
                }) if e == episode
                    && self.plans.awaiting.is_some_and(|(m, s, _)| (m, s) == (module, step))
                    && self.plans.answer.is_none()
                    // as many rounds as are left, up to PLAN_ROUNDS
                    && plan.as_slice().len()
                        == PLAN_ROUNDS.min(self.cfg.steps.saturating_sub(step)) as usize =>
                {
                    self.plans.answer = Some(Answer::Plan(plan));
                    return Ok(TurnEnd::Planned);
                }
                other => {
                    refuse!(self, ?other, "request refused: not the plan awaited");
                }
            },
            Incoming::Ctrl(bytes)
                if direction_of(&bytes) == Some(Direction::AgentToWorld as u8) =>
            {
                if self.take_table(&bytes, episode) {
                    return Ok(TurnEnd::Planned);
                }
            }
            Incoming::Ctrl(_) if !self.sent_by_the_coordinator() => {}
            Incoming::Ctrl(bytes) => {
                if let Some(m) = self.control_mid_episode(&bytes)? {
                    if let Some(book) = self.plans.books.get_mut(m as usize) {
                        book.clear();
                    }
                    if awaited == Some(m) {
                        return Ok(TurnEnd::Inert);
                    }
                }
            }
        }
        Ok(TurnEnd::Waiting)
    }

    /// An agent's table: taken as the awaited answer if it is one (its sender's, for the
    /// look awaited, well formed, planning the looked-at view); refused and counted else.
    fn take_table(&mut self, bytes: &[u8], episode: u32) -> bool {
        let sender = self.t.last_sender();
        let t: Table = match decode(Direction::AgentToWorld, bytes) {
            Ok(t) => t,
            Err(e) => {
                refuse!(self, ?sender, error = %e, "table refused: it does not decode");
                return false;
            }
        };
        let Some((m, s, view)) = self.plans.awaiting else {
            refuse!(
                self,
                ?sender,
                module = t.module,
                "table refused: no look awaits it"
            );
            return false;
        };
        let rounds = TABLE_ROUNDS.min(self.cfg.steps.saturating_sub(s));
        let why = if sender != Some(Peer::Agent(t.module)) {
            Some("its sender is not that module's agent".to_string())
        } else if (t.module, t.episode, t.from) != (m, episode, s) || self.plans.answer.is_some() {
            Some("not the answer to the look awaited".to_string())
        } else if t.rounds != rounds {
            Some(format!("{} rounds, {rounds} expected", t.rounds))
        } else if let Err(e) = t.validate(self.cfg.observation.count(), self.cfg.actions.count()) {
            Some(e)
        } else if t.plan_of(view).is_none() {
            Some("no plan of the looked-at view".to_string())
        } else {
            None
        };
        if let Some(why) = why {
            refuse!(
                self,
                ?sender,
                module = t.module,
                episode = t.episode,
                step = t.from,
                "table refused: {why}"
            );
            return false;
        }
        self.plans.answer = Some(Answer::Table(t));
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_book_plays_the_plan_of_the_view_seen() {
        let mut b = Book::default();
        b.take_table(&Table {
            module: 0,
            episode: 0,
            from: 4,
            rounds: 3,
            views: vec![2, 7],
            actions: vec![1, 2, 3, 4, 5, 6],
        });
        assert_eq!(b.action(2, 4), Some(1));
        assert_eq!(b.action(7, 6), Some(6));
        assert_eq!(b.action(7, 7), None, "past the table");
        assert_eq!(b.action(7, 3), None, "before it");
        assert_eq!(b.action(3, 5), None, "a view it has no plan of");
        assert!(b.covers(6) && !b.covers(7));
        // a new view's plan joins the table's
        b.put(3, 5, &[8, 8]);
        assert_eq!(b.action(3, 6), Some(8));
        assert_eq!(b.action(2, 5), Some(2));
        // without a table a look's plan replaces every other
        b.clear();
        b.put(2, 0, &[1, 1]);
        b.put(7, 1, &[5]);
        assert_eq!(b.action(2, 1), None);
        assert_eq!(b.action(7, 1), Some(5));
    }
}
