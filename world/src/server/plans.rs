//! The synchronous episode in planned rounds: at a module's first turn the world tells it
//! what it sees (`Look`) and the agent answers with its actions for the rounds to come
//! (`Plan`, up to [`PLAN_ROUNDS`]), each drawn with that round's uniform. At each later
//! turn the world takes the round's planned action if the module still sees what the plan
//! was made for, and looks again when its view changed or the plan ran out. The turns, the
//! draws, the counters and the curve are those of the turn-by-turn protocol (`sync.rs`),
//! draw for draw; a module's agent is woken only when its view changed since its last
//! plan (and once every [`PLAN_ROUNDS`] rounds), not at every turn.

use super::sync::TurnEnd;
use super::{World, WorldError};
use crate::episode::Turn;
use shared::messages::agent_to_world::{AgentToWorld, Plan};
use shared::messages::world_to_agent::WorldToAgent;
use shared::messages::PLAN_ROUNDS;
use shared::transport::{Incoming, StateBroadcast, Transport};

/// Every module's plan.
#[derive(Clone, Debug, Default)]
pub(super) struct PlanBook {
    plans: Vec<Option<Held>>,
    /// The look awaiting its plan: (module, round).
    awaiting: Option<(u32, u32)>,
    /// The plan that answered it.
    answer: Option<Plan>,
}

/// A module's plan: the view it holds for and the rounds it covers.
#[derive(Clone, Copy, Debug)]
struct Held {
    observation: u32,
    from: u32,
    plan: Plan,
}

impl Held {
    /// The action of round `step` if the plan covers it.
    fn action(&self, step: u32) -> Option<u8> {
        let k = step.checked_sub(self.from)? as usize;
        self.plan.as_slice().get(k).copied()
    }
}

impl<T: Transport + StateBroadcast> World<T> {
    /// One synchronous episode in planned rounds (see the module docs).
    pub(super) fn run_planned(&mut self, episode: u32, beta: f64) -> Result<(), WorldError> {
        self.core.begin();
        let n = self.core.modules() as usize;
        self.plans.plans.clear();
        self.plans.plans.resize(n, None);
        loop {
            match self.core.next_turn() {
                Turn::Act { module: id, step } => {
                    let now = self.core.observe(id);
                    let held = self.plans.plans[id as usize];
                    let planned = held
                        .filter(|h| h.observation == now)
                        .and_then(|h| h.action(step));
                    let action = match planned {
                        Some(a) => a,
                        None => {
                            if held.and_then(|h| h.action(step)).is_some() {
                                self.round_stats.rechecks += 1;
                            }
                            let Some(plan) = self.look(id, episode, step, now, beta)? else {
                                self.plans.plans[id as usize] = None;
                                continue;
                            };
                            self.plans.plans[id as usize] = Some(Held {
                                observation: now,
                                from: step,
                                plan,
                            });
                            plan.as_slice()[0]
                        }
                    };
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

    /// Tells module `id` what it sees from round `step` on and waits for its plan; `None`
    /// if it became inert.
    fn look(
        &mut self,
        id: u32,
        episode: u32,
        step: u32,
        observation: u32,
        beta: f64,
    ) -> Result<Option<Plan>, WorldError> {
        let msg = WorldToAgent::Look {
            module: id,
            episode,
            step,
            observation,
            beta,
        };
        if !self.send_to_agent(id, episode, &msg)? {
            return Ok(None);
        }
        self.round_stats.frames += 1;
        self.plans.awaiting = Some((id, step));
        self.plans.answer = None;
        let end = self.await_plan(id, episode, step);
        self.plans.awaiting = None;
        match end? {
            TurnEnd::Acted(_) => Ok(self.plans.answer.take()),
            _ => Ok(None),
        }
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
                    && self.plans.awaiting == Some((module, step))
                    && self.plans.answer.is_none()
                    // as many rounds as are left, up to PLAN_ROUNDS
                    && plan.as_slice().len()
                        == PLAN_ROUNDS.min(self.cfg.steps.saturating_sub(step)) as usize =>
                {
                    self.plans.answer = Some(plan);
                    return Ok(TurnEnd::Acted(0));
                }
                other => {
                    refuse!(self, ?other, "request refused: not the plan awaited");
                }
            },
            Incoming::Ctrl(_) if !self.sent_by_the_coordinator() => {}
            Incoming::Ctrl(bytes) => {
                if let Some(m) = self.control_mid_episode(&bytes)? {
                    if let Some(slot) = self.plans.plans.get_mut(m as usize) {
                        *slot = None;
                    }
                    if awaited == Some(m) {
                        return Ok(TurnEnd::Inert);
                    }
                }
            }
        }
        Ok(TurnEnd::Waiting)
    }
}
