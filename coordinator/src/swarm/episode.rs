//! One episode as the coordinator runs it: the world plays it (`RunEpisode` ...
//! `EpisodeDone`), the agents learn from its reward (`EpisodeEnd`; pooled: `Counts`, the
//! sum back in `PooledUpdate`; then `Updated`; learning by agreement: nothing from the
//! coordinator, the agents agree among themselves and answer `Agreed`), and the
//! accounting is checked. Pooled learners that the world told what they played
//! (`EpisodeDone::played`: planned rounds with tables) send their `Counts` on the world's
//! word, without an `EpisodeEnd`, perhaps before the world's report reaches us.

use super::driver::Driver;
use super::failures::world_saw_gone;
use super::inbox::Up;
use super::nodes::Nodes;
use super::traffic::EpisodeTraffic;
use agent::SparseCounts;
use anyhow::{bail, Result};
use learning::engine::EpisodeResult;
use shared::config::Learning;
use shared::messages::agent_to_coordinator::AgentToCoordinator;
use shared::messages::coordinator_to_agent::CoordinatorToAgent;
use shared::messages::coordinator_to_world::CoordinatorToWorld;
use shared::messages::world_to_coordinator::WorldToCoordinator;
use shared::transport::Transport;

impl<T: Transport, N: Nodes> Driver<T, N> {
    /// One episode: the world runs it, the agents learn from its reward.
    pub(super) fn run_episode(&mut self, e: u32, beta: f64) -> Result<EpisodeResult> {
        let cfg = self.cfg.clone();
        let cfg = &cfg;
        let dead_before = self.roster.dead.iter().filter(|&&d| d).count() as u64;
        let started = std::time::Instant::now();
        self.tell_world(&CoordinatorToWorld::RunEpisode {
            episode: e,
            modules: self.roster.n,
            beta,
        })?;
        // Learning by agreement: agents that finish their agreement before the world's
        // report reaches us answer early; so may pooled learners' counters.
        let mut early: Vec<(u32, Answer)> = Vec::new();
        let mut early_counts: Vec<(u32, SparseCounts)> = Vec::new();
        let done = loop {
            match self.next("the world to finish the episode")? {
                Up::World(WorldToCoordinator::EpisodeDone(done)) => break done,
                Up::Agent(AgentToCoordinator::Counts {
                    module,
                    episode,
                    counts,
                }) if episode == e && cfg.learning == Learning::Pooled => {
                    early_counts.push((module, SparseCounts::from_wire(counts)))
                }
                Up::Agent(m @ AgentToCoordinator::Agreed { .. }) => match agreed(m, e) {
                    Ok(v) if !early.iter().any(|x| x.0 == v.0) => early.push(v),
                    Ok(_) => {}
                    Err(m) => bail!("unexpected message from an agent mid-episode: {m:?}"),
                },
                Up::Died(i, why) => self.on_death(i, &why)?,
                Up::World(WorldToCoordinator::AgentSilent { module, episode }) => {
                    self.silent(module, episode)?
                }
                Up::World(WorldToCoordinator::AgentGone { module, episode }) => {
                    self.gone(module, &world_saw_gone(episode))?
                }
                Up::World(WorldToCoordinator::Problem { message }) => {
                    bail!("world-server: {message}")
                }
                Up::World(m) => bail!("unexpected message from the world-server: {m:?}"),
                Up::Agent(AgentToCoordinator::Problem { module, message }) => {
                    bail!("agent {module}: {message}")
                }
                Up::Agent(m) => bail!("unexpected message from an agent mid-episode: {m:?}"),
            }
        };
        self.world_refused = done.refused;
        let played = started.elapsed();
        if done.episode != e {
            bail!(
                "the world-server finished episode {}, expected {e}",
                done.episode
            );
        }
        let living = u64::from(self.roster.n) - dead_before;
        if self.events.is_empty() && done.requests != living * u64::from(cfg.steps) {
            bail!(
                "episode {e}: the world answered {} action requests, expected {living} x {}",
                done.requests,
                cfg.steps
            );
        }
        // The robot's reward, for the curve; learning by agreement sends it to no one.
        let reward = world::episode::reward(done.sum_x_start, done.sum_x_end, done.modules);
        let mut traffic = EpisodeTraffic {
            episode: e,
            turn_frames: done.turn_frames,
            rechecks: done.rechecks,
            ..Default::default()
        };
        // What the agents learn from: the reward, less its running mean with a baseline
        // (`learning::reward`, the engine's arithmetic; without one, the reward itself).
        let learn_from = if cfg.learning == Learning::Agreement {
            reward
        } else {
            self.baseline.advantage(0, reward)
        };
        // Pooled learners the world told what they played need no EpisodeEnd.
        if done.played.windows(2).any(|w| w[0] >= w[1])
            || done.played.last().is_some_and(|&i| i >= self.roster.n)
        {
            bail!(
                "episode {e}: the world-server's list of the modules it told what they played \
                 is not increasing below {} modules",
                self.roster.n
            );
        }
        let told: &[u32] = if cfg.learning == Learning::Pooled {
            &done.played
        } else {
            &[]
        };
        if cfg.learning != Learning::Agreement {
            let living = self.living().count();
            let told_living = told.iter().filter(|&&i| !self.is_dead(i));
            traffic.coordinator_learning += (living - told_living.count()) as u64;
            self.tell_episode_end(e, learn_from, told)?;
        }
        if cfg.learning == Learning::Pooled {
            let waiting = all_but(self.roster.n, early_counts.iter().map(|x| x.0));
            let mut parts = self.collect_from(&waiting, "the agents' counters", |m| match m {
                AgentToCoordinator::Counts {
                    module,
                    episode,
                    counts,
                } if episode == e => Ok((module, SparseCounts::from_wire(counts))),
                other => Err(other),
            })?;
            for (i, c) in early_counts {
                if i < self.roster.n && !self.is_dead(i) {
                    parts[i as usize].get_or_insert(c);
                }
            }
            let obs = cfg.observation.count();
            let sum = SparseCounts::sum(parts.iter().flatten(), obs, cfg.actions.count());
            traffic.counts_to_coordinator += parts.iter().flatten().count() as u64;
            traffic.coordinator_learning += self.living().count() as u64;
            self.tell_agents(&CoordinatorToAgent::PooledUpdate {
                episode: e,
                reward: learn_from,
                counts: sum.to_wire(),
            })?;
        }
        let waiting = all_but(self.roster.n, early.iter().map(|x| x.0));
        let mut updates = self.collect_from(&waiting, "the agents' updates", |m| match m {
            AgentToCoordinator::Updated {
                module,
                episode,
                checksum,
                moved,
            } if episode == e && cfg.learning != Learning::Agreement => Ok((
                module,
                Answer {
                    checksum,
                    moved,
                    messages: 0,
                    bytes: 0,
                },
            )),
            m @ AgentToCoordinator::Agreed { .. } if cfg.learning == Learning::Agreement => {
                agreed(m, e)
            }
            other => Err(other),
        })?;
        for (i, v) in early {
            if !self.is_dead(i) {
                updates[i as usize] = Some(v);
            }
        }
        // Where an episode's time goes (RUST_LOG=coordinator=debug): the world playing it,
        // then the agents learning from it (the control messages of the episode's end).
        tracing::debug!(
            episode = e,
            play_ms = played.as_secs_f64() * 1e3,
            learn_ms = (started.elapsed() - played).as_secs_f64() * 1e3,
            "episode timed"
        );
        let got: Vec<Answer> = updates.into_iter().flatten().collect();
        traffic.agent_to_agent = got.iter().map(|g| g.messages).sum();
        traffic.agent_to_agent_bytes = got.iter().map(|g| g.bytes).sum();
        self.traffic.record(traffic);
        let agents_moved: u64 = got.iter().map(|g| g.moved).sum();
        if cfg.execution == shared::config::Execution::Async
            && self.events.is_empty()
            && agents_moved != done.moves
        {
            bail!(
                "episode {e}: the world applied {} moves, the agents were told of {agents_moved}",
                done.moves
            );
        }
        if cfg.learning == Learning::Pooled
            && got.windows(2).any(|w| w[0].checksum != w[1].checksum)
        {
            bail!("pooled learners diverged after episode {e}: their parameters differ");
        }
        Ok(EpisodeResult {
            episode: e,
            modules: done.modules,
            reward,
            moves: done.moves,
            failed: done.failed,
        })
    }
}

/// The modules `0..n` but those of `answered` (the ones that answered early), in
/// increasing order.
fn all_but(n: u32, answered: impl Iterator<Item = u32>) -> Vec<u32> {
    let mut early = vec![false; n as usize];
    for i in answered {
        if let Some(e) = early.get_mut(i as usize) {
            *e = true;
        }
    }
    (0..n).filter(|&i| !early[i as usize]).collect()
}

/// An agent's answer at an episode's end: its parameters' checksum, its moves (async),
/// and the agreement messages (and bytes) it sent.
#[derive(Clone, Copy, Debug)]
struct Answer {
    checksum: u64,
    moved: u64,
    messages: u64,
    bytes: u64,
}

/// An `Agreed` of episode `e`.
fn agreed(m: AgentToCoordinator, e: u32) -> std::result::Result<(u32, Answer), AgentToCoordinator> {
    match m {
        AgentToCoordinator::Agreed {
            module,
            episode,
            checksum,
            moved,
            messages,
            bytes,
        } if episode == e => Ok((
            module,
            Answer {
                checksum,
                moved,
                messages,
                bytes,
            },
        )),
        other => Err(other),
    }
}

impl<T: Transport, N: Nodes> Driver<T, N> {
    /// Every living agent not in `told` (sorted) hears that episode `e` ended with
    /// `reward`.
    fn tell_episode_end(&mut self, e: u32, reward: f64, told: &[u32]) -> Result<()> {
        self.tell_agents_but(&CoordinatorToAgent::EpisodeEnd { episode: e, reward }, told)
    }
}
