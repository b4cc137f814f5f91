//! One robot's world between and during episodes ([`Env`]), its execution
//! ([`Execution`]) and the asynchronous clocks ([`Clocks`]); the Python classes of
//! `lib.rs` hold it.

use crate::{action_set_name, value_error};
use pyo3::exceptions::PyRuntimeError;
use pyo3::prelude::*;
use shared::rng::{self, Pcg64Mcg, Stream};
use std::cmp::Reverse;
use std::collections::BinaryHeap;
use world::episode::{EpisodeCore, Rules, Turn};
use world::Lattice;

/// An asynchronous episode's clocks (model.md section 4, `coordinator::engine`'s
/// `run_async`, step by step): every module ticks at exponential waiting times of mean
/// `period` drawn from the world's stream, observes at its tick and acts `delay` later on
/// that observation; a hold action puts its next tick 2 or 4 waits later. The events are
/// ordered by time, ties by the order they were scheduled in, exactly as the engine's.
#[derive(Clone, Debug)]
pub(crate) struct Clocks {
    pub(crate) period: f64,
    pub(crate) delay: f64,
    /// (time as ordered bits, sequence, module, is_act), smallest first.
    pub(crate) heap: BinaryHeap<Reverse<(u64, u64, u32, bool)>>,
    pub(crate) seq: u64,
    /// What each module saw at its last tick (the lattice at the start before its first).
    pub(crate) seen: Vec<u32>,
    /// The time of the action under way.
    pub(crate) now: f64,
}

/// A time `t >= 0` as a key whose integer order is the numeric order.
pub(crate) fn time_key(t: f64) -> u64 {
    t.to_bits()
}

impl Clocks {
    pub(crate) fn new(period: f64, delay: f64) -> Clocks {
        Clocks {
            period: period.max(1e-9),
            delay,
            heap: BinaryHeap::new(),
            seq: 0,
            seen: Vec::new(),
            now: 0.0,
        }
    }

    pub(crate) fn push(&mut self, t: f64, id: u32, is_act: bool) {
        self.heap.push(Reverse((time_key(t), self.seq, id, is_act)));
        self.seq += 1;
    }
}

/// How the world is executed: synchronous rounds, or the asynchronous clocks.
#[derive(Clone, Debug)]
pub(crate) enum Execution {
    Sync,
    Async(Box<Clocks>),
}

/// One robot's world between and during episodes.
#[derive(Clone)]
pub(crate) struct Env {
    pub(crate) core: EpisodeCore,
    pub(crate) exec: Execution,
    /// The next module to act (`Turn::Act`; in an asynchronous episode `step` is the
    /// module's own action count) or `Turn::EpisodeEnd`; `None` before the first reset.
    pub(crate) turn: Option<Turn>,
    /// Whether some module of the round under way has acted.
    pub(crate) mid_round: bool,
    /// The world's stream at the episode's start and the actions taken since, in order:
    /// the episode replays from them exactly (how a pickled world is restored).
    pub(crate) begin_rng: Option<Pcg64Mcg>,
    pub(crate) log: Vec<u8>,
}

impl Env {
    pub(crate) fn new(rules: Rules, initial: Lattice, seed: u64, exec: Execution) -> Env {
        Env {
            core: EpisodeCore::new(rules, initial, seed),
            exec,
            turn: None,
            mid_round: false,
            begin_rng: None,
            log: Vec::new(),
        }
    }

    pub(crate) fn n(&self) -> u32 {
        self.core.modules()
    }

    /// Starts an episode; with a seed, the world's stream starts anew from it
    /// (`shared::rng::stream(seed, Stream::World)`, as the engine's does), else it goes on.
    pub(crate) fn reset(&mut self, seed: Option<u64>) {
        if let Some(s) = seed {
            self.core.set_rng(rng::stream(s, Stream::World));
        }
        self.begin_rng = Some(self.core.rng().clone());
        self.log.clear();
        self.mid_round = false;
        match &mut self.exec {
            Execution::Sync => self.core.begin(),
            Execution::Async(c) => {
                // As the engine: every module's first tick, in id order, from the stream.
                self.core.begin_async();
                c.heap.clear();
                c.seq = 0;
                c.now = 0.0;
                let n = self.core.modules();
                c.seen = (0..n).map(|i| self.core.observe(i)).collect();
                for id in 0..n {
                    let t = rng::exponential(self.core.rng_mut(), c.period);
                    c.push(t, id, false);
                }
            }
        }
        self.advance();
    }

    /// Moves on to the next module's action (past a round's end, or past the clock ticks
    /// where modules observe) or to the episode's end.
    pub(crate) fn advance(&mut self) {
        match &mut self.exec {
            Execution::Sync => loop {
                match self.core.next_turn() {
                    Turn::RoundEnd { .. } => continue,
                    t => {
                        self.turn = Some(t);
                        return;
                    }
                }
            },
            Execution::Async(c) => {
                while let Some(&Reverse((tk, _, id, is_act))) = c.heap.peek() {
                    let t = f64::from_bits(tk);
                    if is_act {
                        // Left on the heap until the action is taken (see `act`).
                        c.now = t;
                        self.turn = Some(Turn::Act {
                            module: id,
                            step: self.core.taken(id),
                        });
                        return;
                    }
                    c.heap.pop();
                    c.seen[id as usize] = self.core.observe(id);
                    c.push(t + c.delay, id, true);
                }
                self.turn = Some(Turn::EpisodeEnd);
            }
        }
    }

    /// The module whose turn it is, and its round (asynchronous: its own action count);
    /// `None` at the episode's end.
    pub(crate) fn current(&self) -> PyResult<Option<(u32, u32)>> {
        match self.turn {
            None => Err(PyRuntimeError::new_err("reset() the world first")),
            Some(Turn::Act { module, step }) => Ok(Some((module, step))),
            Some(_) => Ok(None),
        }
    }

    pub(crate) fn check_action(&self, a: i64) -> PyResult<usize> {
        let k = self.core.rules().actions.count();
        if a < 0 || a as usize >= k {
            return Err(value_error(format!(
                "action {a} is not in 0..{k} (the {} action set)",
                action_set_name(self.core.rules().actions)
            )));
        }
        Ok(a as usize)
    }

    /// What module `id` acts on: the lattice now (synchronous: it observes just before
    /// its turn), or what it saw at its last clock tick (asynchronous).
    pub(crate) fn view(&self, id: u32) -> u32 {
        match &self.exec {
            Execution::Sync => self.core.observe(id),
            Execution::Async(c) => c.seen[id as usize],
        }
    }

    /// The current module takes action `a`: whether it moved and its move along x (-1, 0
    /// or 1); the turn passes on.
    pub(crate) fn act(&mut self, a: usize) -> PyResult<(u32, bool, i32)> {
        let Some((module, round)) = self.current()? else {
            return Err(PyRuntimeError::new_err(
                "the episode is over: reset() the world",
            ));
        };
        let x0 = self.core.lattice().position(module).x;
        let moved = match &mut self.exec {
            Execution::Sync => self.core.apply(module, a),
            Execution::Async(c) => {
                let Reverse((tk, ..)) = c.heap.pop().expect("the action under way");
                let t = f64::from_bits(tk);
                let moved = self.core.act_async(module, a, true);
                if self.core.owes(module) {
                    let mut next = t;
                    for _ in 0..self.core.rules().actions.hold(a) {
                        next += rng::exponential(self.core.rng_mut(), c.period);
                    }
                    c.push(next, module, false);
                }
                moved
            }
        };
        let dx = self.core.lattice().position(module).x - x0;
        // Actions fit a byte (at most 11); the log replays the episode.
        self.log.push(a as u8);
        self.advance();
        self.mid_round = matches!(self.exec, Execution::Sync)
            && matches!(self.turn, Some(Turn::Act { step, .. }) if step == round);
        Ok((module, moved, dx))
    }

    /// One synchronous round: each module, at its turn in the world's order, takes
    /// `actions[module]` against the lattice as it is then. `moved` and `dx` get each
    /// module's outcome.
    pub(crate) fn round(&mut self, actions: &[i64], moved: &mut [bool], dx: &mut [i32]) -> PyResult<()> {
        if matches!(self.exec, Execution::Async(_)) {
            return Err(PyRuntimeError::new_err(
                "an asynchronous episode has no rounds: step it one action at a time (act)",
            ));
        }
        let n = self.n() as usize;
        if actions.len() != n {
            return Err(value_error(format!(
                "{} actions for {n} modules",
                actions.len()
            )));
        }
        for &a in actions {
            self.check_action(a)?;
        }
        let Some((_, round)) = self.current()? else {
            return Err(PyRuntimeError::new_err(
                "the episode is over: reset() the world",
            ));
        };
        if self.mid_round {
            return Err(PyRuntimeError::new_err(
                "a round is under way (modules stepped one at a time): finish it with act()",
            ));
        }
        while let Some((m, r)) = self.current()? {
            if r != round {
                break;
            }
            let (m2, mv, d) = self.act(actions[m as usize] as usize)?;
            debug_assert_eq!(m, m2);
            moved[m as usize] = mv;
            dx[m as usize] = d;
        }
        Ok(())
    }

    pub(crate) fn observations(&self) -> Vec<u32> {
        (0..self.n()).map(|i| self.core.observe(i)).collect()
    }

    pub(crate) fn sum_x_delta(&self) -> i64 {
        self.core.lattice().sum_x() - self.core.start_sum_x()
    }

    /// Puts the world where `saved` (this world's options, another state) was: its
    /// stream, and the episode under way replayed from its start's stream and actions.
    pub(crate) fn restore(&mut self, now: Pcg64Mcg, begin: Option<Pcg64Mcg>, log: &[u8]) -> PyResult<()> {
        let Some(begin) = begin else {
            self.core.set_rng(now);
            return Ok(());
        };
        self.core.set_rng(begin);
        self.reset(None);
        for &a in log {
            let a = self.check_action(i64::from(a))?;
            if self.current()?.is_none() {
                return Err(value_error(
                    "world state: more actions than the episode has",
                ));
            }
            self.act(a)?;
        }
        if rng::save_state(self.core.rng()) != rng::save_state(&now) {
            return Err(value_error(
                "world state: the episode does not replay to the saved stream",
            ));
        }
        Ok(())
    }
}
