//! The synchronous episode in batched rounds: at each round's start the world tells every
//! active module what it sees (`RoundStart`, all at once); the agents answer with the
//! action they would take, each drawing its one uniform of the round; at a module's turn
//! the world takes its proposal if the module still sees what it was told, and otherwise
//! tells it the new view (`Recheck`) and takes the action it chooses again with the same
//! draw (`Rechosen`). The turns, the draws, the counters and the curve are those of the
//! turn-by-turn protocol (`sync.rs`), draw for draw; what changes is how often each
//! process is woken: once per round and per recheck instead of once per turn.

use super::sync::TurnEnd;
use super::{World, WorldError};
use crate::episode::Turn;
use shared::messages::agent_to_world::AgentToWorld;
use shared::messages::world_to_agent::WorldToAgent;
use shared::transport::{Incoming, StateBroadcast, Transport};

/// How a synchronous round is played over the transport.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum RoundProtocol {
    /// One `YourTurn` and one `Act` per turn, in the round's order.
    Turns,
    /// Every module's observation at the round's start, the proposals back in any
    /// order, a recheck only where a module's view changed before its turn.
    Batched,
    /// Each module's actions planned for the rounds to come under its view, asked again
    /// only when its view changed or the plan ran out (`plans.rs`). The default: the
    /// fastest of the three everywhere it was measured (BENCHMARKS.md).
    #[default]
    Plans,
}

impl std::str::FromStr for RoundProtocol {
    type Err = String;

    fn from_str(s: &str) -> Result<RoundProtocol, String> {
        match s {
            "turns" => Ok(RoundProtocol::Turns),
            "batched" => Ok(RoundProtocol::Batched),
            "plans" => Ok(RoundProtocol::Plans),
            other => Err(format!("`{other}`: expected `turns`, `batched` or `plans`")),
        }
    }
}

impl std::fmt::Display for RoundProtocol {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            RoundProtocol::Turns => "turns",
            RoundProtocol::Batched => "batched",
            RoundProtocol::Plans => "plans",
        })
    }
}

/// The round under way, module by module.
#[derive(Clone, Debug, Default)]
pub(super) struct RoundBook {
    /// The round (its step) the book is for.
    step: Option<u32>,
    /// What each module was told it sees (`None`: not asked in this round).
    told: Vec<Option<u32>>,
    /// Each module's action, once it came.
    answer: Vec<Option<u8>>,
    /// A recheck sent and not yet answered.
    rechecking: Vec<bool>,
}

/// What the synchronous rounds cost over the run (each episode's share goes to the
/// coordinator in `EpisodeDone`; the run's is logged at the world's end).
#[derive(Clone, Copy, Debug, Default)]
pub(super) struct RoundStats {
    pub rounds: u64,
    pub turns: u64,
    /// Frames to agents for their turns (`YourTurn`, `RoundStart`, `Recheck`).
    pub frames: u64,
    pub rechecks: u64,
}

impl RoundBook {
    fn open(&mut self, modules: usize, step: u32) {
        self.step = Some(step);
        self.told.clear();
        self.told.resize(modules, None);
        self.answer.clear();
        self.answer.resize(modules, None);
        self.rechecking.clear();
        self.rechecking.resize(modules, false);
    }
}

impl<T: Transport + StateBroadcast> World<T> {
    /// One synchronous episode in batched rounds (see the module docs).
    pub(super) fn run_batched(&mut self, episode: u32, beta: f64) -> Result<(), WorldError> {
        self.core.begin();
        self.book.step = None;
        loop {
            match self.core.next_turn() {
                Turn::Act { module: id, step } => {
                    if self.book.step != Some(step) {
                        self.open_round(episode, step, beta)?;
                    }
                    if let Some(action) = self.batched_turn(id, episode, step, beta)? {
                        self.core.apply(id, usize::from(action));
                        self.round_stats.turns += 1;
                    }
                }
                Turn::RoundEnd { step } => self.publish(episode, step),
                Turn::EpisodeEnd => return Ok(()),
            }
        }
    }

    /// Round `step` begins: every active module is told what it sees.
    fn open_round(&mut self, episode: u32, step: u32, beta: f64) -> Result<(), WorldError> {
        let n = self.core.modules() as usize;
        self.book.open(n, step);
        self.round_stats.rounds += 1;
        let order = self.core.round_order().to_vec();
        for id in order {
            if self.core.is_inert(id) {
                continue;
            }
            self.tell_round_start(id, episode, step, beta)?;
        }
        Ok(())
    }

    fn tell_round_start(
        &mut self,
        id: u32,
        episode: u32,
        step: u32,
        beta: f64,
    ) -> Result<bool, WorldError> {
        let observation = self.core.observe(id);
        let msg = WorldToAgent::RoundStart {
            module: id,
            episode,
            step,
            observation,
            beta,
        };
        let sent = self.send_to_agent(id, episode, &msg)?;
        if sent {
            self.book.told[id as usize] = Some(observation);
            self.round_stats.frames += 1;
        }
        Ok(sent)
    }

    /// Module `id`'s turn in round `step`: its proposal, or its choice again if its view
    /// changed since it was told; `None` if it became inert.
    fn batched_turn(
        &mut self,
        id: u32,
        episode: u32,
        step: u32,
        beta: f64,
    ) -> Result<Option<u8>, WorldError> {
        let i = id as usize;
        // A module made active again in the middle of the round was not told: it is
        // now, and its answer is the turn's.
        if self.book.told[i].is_none() && !self.tell_round_start(id, episode, step, beta)? {
            return Ok(None);
        }
        let TurnEnd::Acted(proposed) = self.await_answer(id, episode, step)? else {
            return Ok(None);
        };
        let now = self.core.observe(id);
        if self.book.told[i] == Some(now) {
            return Ok(Some(proposed));
        }
        self.round_stats.rechecks += 1;
        let msg = WorldToAgent::Recheck {
            module: id,
            episode,
            step,
            observation: now,
        };
        if !self.send_to_agent(id, episode, &msg)? {
            return Ok(None);
        }
        self.round_stats.frames += 1;
        self.book.told[i] = Some(now);
        self.book.answer[i] = None;
        self.book.rechecking[i] = true;
        match self.await_answer(id, episode, step)? {
            TurnEnd::Acted(a) => Ok(Some(a)),
            _ => Ok(None),
        }
    }

    /// Waits until module `id`'s answer for (episode, step) is in, keeping the other
    /// modules' proposals that come meanwhile; refuses and counts anything else.
    fn await_answer(&mut self, id: u32, episode: u32, step: u32) -> Result<TurnEnd, WorldError> {
        if self.core.is_inert(id) {
            return Ok(TurnEnd::Inert);
        }
        let answered =
            |w: &Self| w.book.answer[id as usize].map_or(TurnEnd::Waiting, TurnEnd::Acted);
        if let end @ TurnEnd::Acted(_) = answered(self) {
            return Ok(end);
        }
        self.await_turn(id, episode, step, |w, msg| {
            match w.take_answer(msg, id, episode, step)? {
                TurnEnd::Inert => Ok(TurnEnd::Inert),
                _ => Ok(answered(w)),
            }
        })
    }

    /// One message while the round (episode, step) is under way and module `id`'s answer
    /// is awaited: a proposal or a rechosen action is booked; `Inert` if module `id`
    /// became inert.
    fn take_answer(
        &mut self,
        msg: Incoming,
        id: u32,
        episode: u32,
        step: u32,
    ) -> Result<TurnEnd, WorldError> {
        match msg {
            Incoming::Hot(f) if !self.sent_by_its_module(&f) => {}
            Incoming::Hot(f) => match AgentToWorld::decode(&f, self.cfg.actions.count()) {
                Ok(m @ (AgentToWorld::Act { .. } | AgentToWorld::Rechosen { .. })) => {
                    self.book_answer(m, episode, step)
                }
                other => {
                    refuse!(self, ?other, "request refused: not an answer of this round");
                }
            },
            Incoming::Ctrl(_) if !self.sent_by_the_coordinator() => {}
            Incoming::Ctrl(bytes) => {
                if self.control_mid_episode(&bytes)? == Some(id) {
                    return Ok(TurnEnd::Inert);
                }
            }
        }
        Ok(TurnEnd::Waiting)
    }

    /// Books a proposal (`Act`, once per module and round, from a module told of it) or a
    /// rechosen action (`Rechosen`, after a recheck); refuses anything else.
    fn book_answer(&mut self, m: AgentToWorld, episode: u32, step: u32) {
        let (module, e, s, action, rechosen) = match m {
            AgentToWorld::Act {
                module,
                episode,
                step,
                action,
            } => (module, episode, step, action, false),
            AgentToWorld::Rechosen {
                module,
                episode,
                step,
                action,
            } => (module, episode, step, action, true),
            _ => return,
        };
        let i = module as usize;
        let current = e == episode && s == step && i < self.book.told.len();
        if current && self.core.is_inert(module) {
            // Told of the round before it became inert: its answer is moot.
            tracing::debug!(module, step, "answer of a module made inert; dropped");
            return;
        }
        let expected = current
            && self.book.told[i].is_some()
            && self.book.answer[i].is_none()
            && self.book.rechecking[i] == rechosen;
        if !expected {
            refuse!(
                self,
                ?m,
                round = step,
                "request refused: not an answer this round awaits"
            );
            return;
        }
        self.book.answer[i] = Some(action);
        self.book.rechecking[i] = false;
    }

    /// Logs what the synchronous rounds cost over the run.
    pub(super) fn log_round_stats(&self) {
        let s = self.round_stats;
        if s.turns == 0 {
            return;
        }
        tracing::info!(
            protocol = %self.opts.rounds,
            rounds = s.rounds,
            turns = s.turns,
            frames = s.frames,
            rechecks = s.rechecks,
            "synchronous rounds: {:.1} % of the turns asked again",
            100.0 * s.rechecks as f64 / s.turns as f64
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_protocols_parse_and_print() {
        for p in [
            RoundProtocol::Turns,
            RoundProtocol::Batched,
            RoundProtocol::Plans,
        ] {
            assert_eq!(p.to_string().parse::<RoundProtocol>(), Ok(p));
        }
        assert!("both".parse::<RoundProtocol>().is_err());
    }
}
