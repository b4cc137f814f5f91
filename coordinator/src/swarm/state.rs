//! The run's state across the nodes: checkpoints (every learner's state and the world's
//! generator), resuming from one, IGAPS stages (the world takes the stage's robot, new
//! agents join, policies carry over) and the learned policies at the end.

use super::driver::Driver;
use super::inbox::Up;
use super::nodes::Nodes;
use anyhow::{bail, Context, Result};
use learning::checkpoint::Checkpoint;
use learning::curve::CurveMark;
use learning::igaps::{carried, StagePlan};
use learning::output::RunDir;
use shared::config::Learning;
use shared::messages::agent_to_coordinator::AgentToCoordinator;
use shared::messages::coordinator_to_agent::CoordinatorToAgent;
use shared::messages::coordinator_to_world::CoordinatorToWorld;
use shared::messages::world_to_coordinator::WorldToCoordinator;
use shared::rng::{self, Stream};
use shared::transport::{Peer, Transport};

impl<T: Transport, N: Nodes> Driver<T, N> {
    /// Every learner's and the world's state after the episodes of the curve at `curve`.
    /// A module that is inert keeps
    /// the policy and stream of the last checkpoint (it has not learned or drawn since it
    /// failed), or the stage's initial ones, and is listed as inert. `None` if every
    /// module is inert or an agent failed while answering (the previous checkpoint
    /// stays).
    pub(super) fn take_checkpoint(&mut self, curve: CurveMark) -> Result<Option<Checkpoint>> {
        let done = curve.rows;
        let living: Vec<u32> = self.living().collect();
        if living.is_empty() {
            tracing::warn!("every module is inert: no checkpoint after episode {done}");
            return Ok(None);
        }
        self.tell_agents(&CoordinatorToAgent::DumpState { episode: done })?;
        let mut states = self.collect_from(&living, "the agents' states", |m| match m {
            AgentToCoordinator::State {
                module,
                policy,
                rng,
                ..
            } => Ok((module, (policy, rng))),
            other => Err(other),
        })?;
        if living.iter().any(|&i| states[i as usize].is_none()) {
            tracing::warn!(
                "an agent failed during the checkpoint after episode {done}: none written"
            );
            return Ok(None);
        }
        self.tell_world(&CoordinatorToWorld::DumpRng)?;
        let world_rng = self.world_rng("its generator state")?;
        let beta = self.cfg.beta.at(done.saturating_sub(1), self.cfg.episodes);
        let independent = !self.cfg.learning.shares_one_policy();
        let mut policies = Vec::new();
        let mut module_rngs = Vec::new();
        let mut inert = Vec::new();
        for i in 0..self.roster.n {
            let (policy, rng) = match states[i as usize].take() {
                Some(s) => s,
                None => {
                    inert.push(i);
                    (self.fallback_policy(i, beta)?, self.fallback_rng(i))
                }
            };
            if independent || (policies.is_empty() && !inert.contains(&i)) {
                policies.push(policy);
            }
            module_rngs.push(rng);
        }
        let ck = Checkpoint {
            inert,
            restarts: self.roster.restarts[..self.roster.n as usize].to_vec(),
            ..Checkpoint::after(&self.cfg, curve, policies, module_rngs, world_rng)
        };
        self.last_checkpoint = Some(ck.clone());
        Ok(Some(ck))
    }

    /// Module `i`'s policy when no live agent can tell it: the last checkpoint's (the
    /// pooled one, or module `i`'s), else the configuration's initial one (written at
    /// temperature `beta`).
    pub(super) fn fallback_policy(&self, i: u32, beta: f64) -> Result<Vec<u8>> {
        let saved = self
            .last_checkpoint
            .as_ref()
            .and_then(|c| match self.cfg.learning {
                Learning::Pooled => c.policies.first(),
                Learning::Independent | Learning::Agreement => c.policies.get(i as usize),
            });
        Ok(match saved {
            Some(p) => p.clone(),
            None => agent::init::initial_policy(&self.cfg)?
                .to_file(beta, "initial")
                .to_bytes(),
        })
    }

    /// Module `i`'s random stream when no live agent can tell it: the last checkpoint's,
    /// else the stage's initial one.
    pub(super) fn fallback_rng(&self, i: u32) -> Vec<u8> {
        match self
            .last_checkpoint
            .as_ref()
            .and_then(|c| c.module_rngs.get(i as usize))
        {
            Some(r) => r.clone(),
            None => rng::save_state(&rng::stream(self.roster.stage_seed, Stream::Module(i))),
        }
    }

    /// The world's answer `Rng`.
    fn world_rng(&mut self, what: &str) -> Result<Vec<u8>> {
        loop {
            match self.next(&format!("the world-server's {what}"))? {
                Up::World(WorldToCoordinator::Rng { rng }) => return Ok(rng),
                Up::Died(i, why) => self.on_death(i, &why)?,
                Up::World(WorldToCoordinator::Problem { message }) => {
                    bail!("world-server: {message}")
                }
                Up::World(m) => bail!("unexpected message from the world-server: {m:?}"),
                Up::Agent(m) => tracing::warn!(?m, "unexpected agent message ignored"),
            }
        }
    }

    /// Puts a checkpoint's state into the freshly started nodes.
    pub(super) fn restore(&mut self, ck: &Checkpoint) -> Result<()> {
        for i in 0..self.roster.n {
            if self.is_dead(i) {
                self.tell_world(&CoordinatorToWorld::SetInert {
                    module: i,
                    inert: true,
                })?;
                continue;
            }
            let policy = match self.cfg.learning {
                Learning::Pooled => ck.policies.first(),
                Learning::Independent | Learning::Agreement => ck.policies.get(i as usize),
            }
            .cloned()
            .context("the checkpoint lacks a policy")?;
            let rng = ck.module_rngs[i as usize].clone();
            self.tell_agent(i, &CoordinatorToAgent::RestoreState { policy, rng })?;
        }
        let got = self.collect("the agents to restore their state", |m| match m {
            AgentToCoordinator::Restored { module } => Ok((module, ())),
            other => Err(other),
        })?;
        if self.living().any(|i| got[i as usize].is_none()) {
            bail!("an agent failed while restoring the checkpoint");
        }
        self.tell_world(&CoordinatorToWorld::RestoreRng {
            rng: ck.world_rng.clone(),
        })?;
        let back = self.world_rng("restored generator state")?;
        if back != ck.world_rng {
            bail!("the world-server did not take the checkpoint's generator state");
        }
        Ok(())
    }

    /// IGAPS: puts stage `k` of `plan` in place. The world takes the stage's robot and
    /// seed; agents the stage adds are started and registered; with `prev` (the policies
    /// the previous stage ended with: one pooled, or one per module), every agent of the
    /// stage takes its carried-over policy (`igaps::carried`) and the stage seed's stream
    /// for its module, exactly as the engine builds a stage (`igaps::stage_engine`).
    pub(super) fn set_up_stage(
        &mut self,
        plan: &StagePlan,
        k: usize,
        prev: Option<Vec<Vec<u8>>>,
    ) -> Result<()> {
        let size = plan.size(k);
        let seed = plan.seed(k);
        let lattice = plan.lattice(k);
        let xy = |v: &[world::Pos]| v.iter().map(|p| (p.x, p.y)).collect::<Vec<_>>();
        self.tell_world(&CoordinatorToWorld::Stage {
            stage: k as u32,
            seed,
            modules: xy(lattice.positions()),
            obstacles: xy(lattice.obstacles()),
        })?;
        loop {
            match self.next("the world-server to set up the stage")? {
                Up::World(WorldToCoordinator::StageReady { stage, modules })
                    if stage == k as u32 && modules == size =>
                {
                    break
                }
                Up::World(WorldToCoordinator::Problem { message }) => {
                    bail!("world-server: {message}")
                }
                Up::Died(i, why) => self.on_death(i, &why)?,
                other => bail!(
                    "unexpected while setting up stage {k}: {}",
                    other.describe()
                ),
            }
        }
        // Agents of modules new in this stage, and of modules whose agent is gone.
        let n = self.roster.n;
        let fresh: Vec<u32> = (0..size).filter(|&i| i >= n || self.is_dead(i)).collect();
        if !fresh.is_empty() {
            tracing::info!(stage = k, agents = ?fresh, "starting the stage's new agent processes");
        }
        for &i in &fresh {
            self.nodes
                .start(Peer::Agent(i), if i >= n { "" } else { ".stage" })?;
        }
        self.register(false, &fresh, self.opts.step_timeout)?;
        self.roster.n = size;
        for &i in &fresh {
            self.roster.dead[i as usize] = false;
        }
        self.roster.stage_seed = seed;
        if let Some(prev) = prev.filter(|p| !p.is_empty()) {
            for i in 0..size {
                let rng = rng::save_state(&rng::stream(seed, Stream::Module(i)));
                let policy = carried(&prev, i).clone();
                self.tell_agent(i, &CoordinatorToAgent::RestoreState { policy, rng })?;
            }
            let got = self.collect("the agents to take the stage's policies", |m| match m {
                AgentToCoordinator::Restored { module } => Ok((module, ())),
                other => Err(other),
            })?;
            if got.iter().take(size as usize).any(Option::is_none) {
                bail!("an agent failed while taking stage {k}'s policies");
            }
        }
        tracing::info!(stage = k, modules = size, seed, "IGAPS stage set up");
        Ok(())
    }

    /// The policies the agents of the stage under way hold (policy file bytes): the
    /// pooled one, or one per module; a module whose agent is gone gets its policy from
    /// the last checkpoint, else the configuration's initial one.
    pub(super) fn stage_policies(&mut self, beta: f64) -> Result<Vec<Vec<u8>>> {
        let pooled = self.cfg.learning == Learning::Pooled;
        let ask: Vec<u32> = if pooled {
            self.living().take(1).collect()
        } else {
            self.living().collect()
        };
        for &i in &ask {
            self.tell_agent(i, &CoordinatorToAgent::DumpState { episode: 0 })?;
        }
        let mut got = self.collect_from(&ask, "the agents' policies", |m| match m {
            AgentToCoordinator::State { module, policy, .. } => Ok((module, policy)),
            other => Err(other),
        })?;
        let count = if pooled { 1 } else { self.roster.n };
        let mut out = Vec::with_capacity(count as usize);
        for i in 0..count {
            let live = if pooled {
                got.iter_mut().find_map(Option::take)
            } else {
                got[i as usize].take()
            };
            out.push(match live {
                Some(p) => p,
                None => self.fallback_policy(i, beta)?,
            });
        }
        Ok(out)
    }

    /// Asks the agents to write their policies (`policy.bin`, `policies/`) and waits for
    /// them. A module whose agent is gone gets its policy from the last checkpoint
    /// (independent learners), or none.
    pub(super) fn write_policies(&mut self, dir: &RunDir, beta: f64) -> Result<()> {
        let cfg = &self.cfg;
        let note = format!("{} seed {} (swarm)", cfg.algorithm.name(), cfg.seed);
        let pooled = cfg.learning == Learning::Pooled;
        let which: Vec<u32> = if pooled {
            self.living().take(1).collect()
        } else {
            (0..self.roster.n).collect()
        };
        std::fs::create_dir_all(dir.path("policies")).context("creating policies/")?;
        let mut asked = Vec::new();
        for &i in &which {
            let path = if pooled {
                dir.path("policy.bin")
            } else {
                dir.path(&format!("policies/module-{i}.bin"))
            };
            if self.is_dead(i) {
                match self
                    .last_checkpoint
                    .as_ref()
                    .and_then(|c| c.policies.get(i as usize))
                {
                    Some(bytes) => dir.write(&format!("policies/module-{i}.bin"), bytes)?,
                    None => tracing::warn!(
                        module = i,
                        "module inert and no checkpoint: no policy saved"
                    ),
                }
                continue;
            }
            let path = std::path::absolute(&path).unwrap_or(path);
            let msg = CoordinatorToAgent::SavePolicy {
                path: path.display().to_string(),
                beta,
                note: note.clone(),
            };
            self.tell_agent(i, &msg)?;
            asked.push(i);
        }
        let got = self.collect_from(&asked, "the agents to save their policies", |m| match m {
            AgentToCoordinator::Saved { module, .. } => Ok((module, ())),
            other => Err(other),
        })?;
        if asked
            .iter()
            .any(|&i| got[i as usize].is_none() && !self.is_dead(i))
        {
            bail!("an agent did not save its policy");
        }
        if !pooled && dir.path("policies/module-0.bin").exists() {
            std::fs::copy(dir.path("policies/module-0.bin"), dir.path("policy.bin"))
                .context("copying module 0's policy to policy.bin")?;
        }
        Ok(())
    }
}
