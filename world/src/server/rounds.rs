//! The synchronous episode on the world-server's side: T rounds, each in a fresh random
//! order (the episode core's, which the engine plays too), each module observing just
//! before its own turn. At a module's turn the world takes the round's planned action
//! for what the module sees now, if it holds a plan of that view covering the round;
//! otherwise it tells the module what it sees (`Look`, with the rounds a plan may cover
//! and whether a table may answer) and waits for the answer: the module's actions for
//! that view from the round on, each drawn with its round's uniform (`Plan`, a hot frame,
//! up to the look's horizon), or for every view the module knows (`Table`, a control
//! message, up to [`TABLE_ROUNDS`]). The turns, the draws, the counters and the curve
//! are the engine's, draw for draw; a module's agent is woken only when it sees a view it
//! has no plan for.
//!
//! [`RoundProtocol`] sets the horizon: `plans` (plans of up to [`PLAN_ROUNDS`] rounds, and
//! tables unless the modules learn by agreement) or `turns` (one round, no table: a look
//! and a one-action plan at every turn, one frame each way, the embedded module's
//! pattern). With tables, the world tells each module it asked for a table the view it had
//! at each round, at the episode's end (`Played`), so that its agent counts the plans played.

use super::{World, WorldError};
use crate::episode::Turn;
use shared::config::Learning;
use shared::messages::agent_to_world::{AgentToWorld, Plan, Table};
use shared::messages::world_to_agent::{Played, WorldToAgent};
use shared::messages::{
    decode, direction_of, encode, Direction, NO_TURN, PLAN_ROUNDS, TABLE_ROUNDS,
};
use shared::transport::{Incoming, Peer, Received, StateBroadcast, Transport};
use std::time::{Duration, Instant};

/// How far ahead a synchronous round is planned (the curve is the same either way).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum RoundProtocol {
    /// A horizon of one round and no table: a `Look` and a one-action `Plan` at every
    /// turn, in the round's order (one frame each way per turn).
    Turns,
    /// Plans of up to [`PLAN_ROUNDS`] rounds under the module's view, and tables of every
    /// view it knows; asked again only when its view changed or the plan ran out. The
    /// default: the fastest everywhere it was measured (BENCHMARKS.md).
    #[default]
    Plans,
}

impl RoundProtocol {
    /// The most rounds a plan may cover.
    pub fn horizon(self) -> u32 {
        match self {
            RoundProtocol::Turns => 1,
            RoundProtocol::Plans => PLAN_ROUNDS,
        }
    }
}

impl std::fmt::Display for RoundProtocol {
    /// The name `--rounds` takes ([`clap::ValueEnum`]).
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        use clap::ValueEnum;
        let name = self.to_possible_value().map(|v| v.get_name().to_owned());
        f.write_str(name.as_deref().unwrap_or("?"))
    }
}

/// What the synchronous rounds cost over the run (each episode's share goes to the
/// coordinator in `EpisodeDone`; the run's is logged at the world's end).
#[derive(Clone, Copy, Debug, Default)]
pub(super) struct RoundStats {
    pub rounds: u64,
    pub turns: u64,
    /// Looks sent.
    pub frames: u64,
    /// Looks at a module whose plan still covered the round (its view changed).
    pub rechecks: u64,
}

/// The world's round state: every module's plans, the look awaiting its answer, the
/// episode's views, and what the rounds cost.
#[derive(Clone, Debug, Default)]
pub(super) struct Rounds {
    books: Vec<Book>,
    /// The look awaiting its answer: (module, round, view).
    awaiting: Option<(u32, u32, u16)>,
    /// Each module's view at each round, module by module (`NO_TURN`: no turn).
    views: Vec<u16>,
    /// The modules asked for a table this episode (told what they played at its end).
    asked: Vec<bool>,
    /// The episode's horizon, and whether its looks allow a table.
    horizon: u32,
    tables: bool,
    pub(super) stats: RoundStats,
}

#[derive(Clone, Debug)]
enum Answer {
    Plan(Plan),
    Table(Table),
}

/// How the wait for a look's answer ended.
#[derive(Clone, Debug)]
enum LookEnd {
    /// The module's plan or table came.
    Answered(Answer),
    /// It became inert while the world waited (the coordinator said so, or it stayed
    /// silent past the turn timeout and the coordinator is there to hear it).
    Inert,
    /// Nothing decisive yet.
    Waiting,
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

impl Rounds {
    /// A synchronous episode of `modules` modules and `steps` rounds begins.
    fn begin(&mut self, modules: usize, steps: usize, horizon: u32, tables: bool) {
        self.books
            .resize_with(modules.max(self.books.len()), Book::default);
        self.books.iter_mut().for_each(Book::clear);
        self.views.clear();
        self.views.resize(modules * steps, NO_TURN);
        self.asked.clear();
        self.asked.resize(modules, false);
        self.horizon = horizon;
        self.tables = tables;
    }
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
    /// One synchronous episode (see the module docs); the lattice is published after
    /// every round.
    pub(super) fn run_sync(&mut self, episode: u32, beta: f64) -> Result<(), WorldError> {
        self.core.begin();
        let steps = self.cfg.steps as usize;
        let tables =
            self.opts.rounds == RoundProtocol::Plans && self.cfg.learning != Learning::Agreement;
        let (n, horizon) = (self.core.modules() as usize, self.opts.rounds.horizon());
        self.rounds.begin(n, steps, horizon, tables);
        loop {
            match self.core.next_turn() {
                Turn::Act { module: id, step } => {
                    // Every observation model has fewer than 2^16 views.
                    let now = self.core.observe(id) as u16;
                    let book = &self.rounds.books[id as usize];
                    let action = match book.action(now, step) {
                        Some(a) => a,
                        None => {
                            if book.covers(step) {
                                self.rounds.stats.rechecks += 1;
                            }
                            if !self.look(id, episode, step, now, beta)? {
                                self.rounds.books[id as usize].clear();
                                continue;
                            }
                            match self.rounds.books[id as usize].action(now, step) {
                                Some(a) => a,
                                // A taken answer always plans the looked-at view.
                                None => continue,
                            }
                        }
                    };
                    self.rounds.views[id as usize * steps + step as usize] = now;
                    self.core.apply(id, usize::from(action));
                    self.rounds.stats.turns += 1;
                }
                Turn::RoundEnd { step } => {
                    self.rounds.stats.rounds += 1;
                    // Most turns wait for no message: what came meanwhile (the
                    // coordinator's orders, strays) is taken once a round.
                    while let Some(msg) = self.t.try_recv()? {
                        self.take_round_message(msg, episode, None)?;
                    }
                    self.publish(episode, step)
                }
                Turn::EpisodeEnd => return Ok(()),
            }
        }
    }

    /// The modules to tell what they played in the episode just over: those asked for a
    /// table and not inert since (a module made inert has no agent to tell: the
    /// coordinator killed it, or its endpoint was gone). Listed in `EpisodeDone`.
    pub(super) fn take_played_list(&mut self) -> Vec<u32> {
        let asked = std::mem::take(&mut self.rounds.asked);
        (0..asked.len() as u32)
            .filter(|&id| asked[id as usize] && !self.core.is_inert(id))
            .collect()
    }

    /// Tells each module of `who` what it played at each round of `episode`, after the
    /// episode's `EpisodeDone` (the coordinator's `EpisodeEnd`, where it sends one, goes
    /// out meanwhile; the agent holds whichever comes first).
    pub(super) fn tell_played(&mut self, episode: u32, who: &[u32]) -> Result<(), WorldError> {
        let steps = self.cfg.steps as usize;
        for &id in who {
            let i = id as usize;
            let played = Played {
                module: id,
                episode,
                views: self.rounds.views[i * steps..(i + 1) * steps].to_vec(),
            };
            let bytes = encode(Direction::WorldToAgent, &played);
            self.deliver(id, episode, |t| t.send_ctrl(Peer::Agent(id), &bytes))?;
        }
        Ok(())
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
            horizon: self.rounds.horizon,
            tables: self.rounds.tables,
        };
        if !self.send_to_agent(id, episode, &msg)? {
            return Ok(false);
        }
        self.rounds.asked[id as usize] |= self.rounds.tables;
        self.rounds.stats.frames += 1;
        self.rounds.awaiting = Some((id, step, observation));
        let end = self.await_answer(id, episode, step);
        self.rounds.awaiting = None;
        let book = &mut self.rounds.books[id as usize];
        match end? {
            LookEnd::Answered(Answer::Plan(plan)) => book.put(observation, step, plan.as_slice()),
            LookEnd::Answered(Answer::Table(t)) => book.take_table(&t),
            LookEnd::Inert | LookEnd::Waiting => return Ok(false),
        }
        Ok(true)
    }

    /// Waits while module `id`'s look in (episode, step) is unanswered: every message is
    /// taken until the answer comes or the module becomes inert; past the turn timeout
    /// the module is reported silent.
    fn await_answer(&mut self, id: u32, episode: u32, step: u32) -> Result<LookEnd, WorldError> {
        let started = Instant::now();
        loop {
            // The turn timeout is checked after every message too, not only when the
            // inbox is quiet: a flood from other agents must not hide a silent one.
            if let Some(msg) = self.t.recv(Duration::from_millis(200))? {
                let end = self.take_round_message(msg, episode, Some(id))?;
                if !matches!(end, LookEnd::Waiting) {
                    return Ok(end);
                }
            }
            if started.elapsed() > self.opts.turn_timeout {
                return self.turn_timed_out(id, episode, step);
            }
        }
    }

    /// Module `id` let its turn in (episode, step) pass the timeout: the coordinator
    /// decides (kill and restart, inert, or abort) and meanwhile the module is a passive
    /// block; without a coordinator the world stops.
    fn turn_timed_out(&mut self, id: u32, episode: u32, step: u32) -> Result<LookEnd, WorldError> {
        if !self.coordinator_alive()? {
            return Err(WorldError::AgentSilent {
                module: id,
                episode,
                step,
                timeout: self.opts.turn_timeout,
                alive: self.t.peer_alive(Peer::Agent(id))?,
            });
        }
        // The coordinator decides; whether the process lives it knows better (its child's
        // exit), so no scan of the transport's nodes here.
        tracing::warn!(id, step, "synchronous turn");
        self.report_silent(id, episode)?;
        Ok(LookEnd::Inert)
    }

    /// One message in a synchronous episode: the awaited answer (`Answered`), the news that
    /// the awaited module `awaited` is inert (`Inert`), a module made inert (its plans
    /// dropped), or anything else refused and counted.
    fn take_round_message(
        &mut self,
        Received { from, msg }: Received,
        episode: u32,
        awaited: Option<u32>,
    ) -> Result<LookEnd, WorldError> {
        match msg {
            Incoming::Hot(f) if !self.sent_by_its_module(from, &f) => {}
            Incoming::Hot(f) => match AgentToWorld::decode(&f, self.cfg.actions.count()) {
                Ok(AgentToWorld::Plan {
                    module,
                    episode: e,
                    step,
                    plan,
                }) if e == episode
                    && self.rounds.awaiting.is_some_and(|(m, s, _)| (m, s) == (module, step))
                    // as many rounds as are left, up to the horizon
                    && plan.as_slice().len()
                        == self.rounds.horizon.min(self.cfg.steps.saturating_sub(step)) as usize =>
                {
                    return Ok(LookEnd::Answered(Answer::Plan(plan)));
                }
                other => {
                    refuse!(self, ?other, "request refused: not the plan awaited");
                }
            },
            Incoming::Ctrl(bytes)
                if direction_of(&bytes) == Some(Direction::AgentToWorld as u8) =>
            {
                if let Some(t) = self.take_table(from, &bytes, episode) {
                    return Ok(LookEnd::Answered(Answer::Table(t)));
                }
            }
            Incoming::Ctrl(_) if !self.sent_by_the_coordinator(from) => {}
            Incoming::Ctrl(bytes) => {
                if let Some(m) = self.control_mid_episode(&bytes)? {
                    if let Some(book) = self.rounds.books.get_mut(m as usize) {
                        book.clear();
                    }
                    if awaited == Some(m) {
                        return Ok(LookEnd::Inert);
                    }
                }
            }
        }
        Ok(LookEnd::Waiting)
    }

    /// An agent's table (from `sender`), if it is the awaited answer (its sender's, for
    /// the look awaited, in rounds that allow tables, well formed, planning the looked-at
    /// view); refused and counted else.
    fn take_table(&mut self, sender: Peer, bytes: &[u8], episode: u32) -> Option<Table> {
        let t: Table = match decode(Direction::AgentToWorld, bytes) {
            Ok(t) => t,
            Err(e) => {
                refuse!(self, ?sender, error = %e, "table refused: it does not decode");
                return None;
            }
        };
        let Some((m, s, view)) = self.rounds.awaiting else {
            refuse!(
                self,
                ?sender,
                module = t.module,
                "table refused: no look awaits it"
            );
            return None;
        };
        let rounds = TABLE_ROUNDS.min(self.cfg.steps.saturating_sub(s));
        let why = if sender != Peer::Agent(t.module) {
            Some("its sender is not that module's agent".to_string())
        } else if (t.module, t.episode, t.from) != (m, episode, s) {
            Some("not the answer to the look awaited".to_string())
        } else if !self.rounds.tables {
            Some("these rounds take no table".to_string())
        } else if t.rounds != rounds {
            Some(format!("{} rounds, {rounds} expected", t.rounds))
        } else if let Err(e) = t.validate(self.cfg.observation.count(), self.cfg.actions.count()) {
            Some(e.to_string())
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
            return None;
        }
        Some(t)
    }

    /// Logs what the synchronous rounds cost over the run.
    pub(super) fn log_round_stats(&self) {
        let s = self.rounds.stats;
        if s.turns == 0 {
            return;
        }
        tracing::info!(
            protocol = %self.opts.rounds,
            rounds = s.rounds,
            turns = s.turns,
            frames = s.frames,
            rechecks = s.rechecks,
            "synchronous rounds: {:.1} % of the turns looked at again",
            100.0 * s.rechecks as f64 / s.turns as f64
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_protocols_parse_and_print() {
        use clap::ValueEnum;
        for p in [RoundProtocol::Turns, RoundProtocol::Plans] {
            assert_eq!(RoundProtocol::from_str(&p.to_string(), false), Ok(p));
        }
        assert_eq!(RoundProtocol::Plans.to_string(), "plans");
        assert!(RoundProtocol::from_str("batched", false).is_err());
        assert_eq!(RoundProtocol::Turns.horizon(), 1);
    }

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
        // a horizon of one round: the plan of the turn alone
        b.put(7, 2, &[3]);
        assert_eq!(b.action(7, 2), Some(3));
        assert!(!b.covers(3));
    }
}
