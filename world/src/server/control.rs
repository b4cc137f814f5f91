//! The coordinator's orders to the world-server besides running an episode: checkpoints
//! of the world's generator, modules made inert or active, IGAPS stages; and what the
//! world tells the coordinator of a silent agent.

use super::{World, WorldError};
use crate::{Lattice, Pos};
use shared::messages::coordinator_to_world::CoordinatorToWorld;
use shared::messages::world_to_coordinator::WorldToCoordinator;
use shared::messages::{decode, Direction};
use shared::rng;
use shared::transport::{StateBroadcast, Transport};

impl<T: Transport + StateBroadcast> World<T> {
    /// Control messages between episodes beyond start and stop.
    pub(super) fn control(&mut self, m: CoordinatorToWorld) -> Result<(), WorldError> {
        match m {
            CoordinatorToWorld::DumpRng => self.send_rng(),
            CoordinatorToWorld::RestoreRng { rng: state } => {
                self.core
                    .set_rng(rng::load_state(&state).ok_or(WorldError::BadRng)?);
                self.send_rng()
            }
            CoordinatorToWorld::Stage {
                stage,
                seed,
                modules,
                obstacles,
            } => {
                let answer = match self.set_stage(seed, &modules, &obstacles) {
                    Ok(()) => WorldToCoordinator::StageReady {
                        stage,
                        modules: modules.len() as u32,
                    },
                    Err(why) => WorldToCoordinator::Problem {
                        message: format!("stage {stage} refused: {why}"),
                    },
                };
                Ok(self.tell_coordinator(&answer)?)
            }
            CoordinatorToWorld::SetInert { module, inert } => {
                if !self.core.set_inert(module, inert) {
                    refuse!(self, module, "inert flag for an unknown module refused");
                }
                Ok(())
            }
            other => {
                tracing::warn!(?other, "unexpected control message ignored");
                Ok(())
            }
        }
    }

    /// A control message from the coordinator mid-episode: `Shutdown` stops the world;
    /// `SetInert` takes effect at once (returns the module made inert); the rest waits
    /// for no one and is ignored.
    pub(super) fn control_mid_episode(&mut self, bytes: &[u8]) -> Result<Option<u32>, WorldError> {
        match decode::<CoordinatorToWorld>(Direction::CoordinatorToWorld, bytes) {
            Ok(CoordinatorToWorld::Shutdown) => Err(WorldError::ShutDownMidEpisode),
            Ok(CoordinatorToWorld::SetInert { module, inert })
                if self.core.set_inert(module, inert) =>
            {
                Ok(inert.then_some(module))
            }
            Ok(other) => {
                tracing::warn!(?other, "control message mid-episode ignored");
                Ok(None)
            }
            Err(e) => Err(WorldError::BadControl(e)),
        }
    }

    /// Module `id` stayed silent past the turn timeout: it is inert from now on, and the
    /// coordinator hears of it (`AgentSilent`) and decides (kill and restart, or abort).
    pub(super) fn report_silent(&mut self, id: u32, episode: u32) -> Result<(), WorldError> {
        tracing::warn!(id, episode, "agent silent past the turn timeout; inert");
        self.tell_coordinator(&WorldToCoordinator::AgentSilent {
            module: id,
            episode,
        })?;
        self.core.set_inert(id, true);
        Ok(())
    }

    /// IGAPS: takes stage robot `modules` on `obstacles` and re-seeds the generator;
    /// refuses a robot larger than the swarm, with two modules in a cell or a module on
    /// an obstacle, or not face-connected.
    fn set_stage(
        &mut self,
        seed: u64,
        modules: &[(i32, i32)],
        obstacles: &[(i32, i32)],
    ) -> Result<(), StageError> {
        let n = modules.len();
        if n == 0 || n > self.agents as usize {
            return Err(StageError::Size {
                n,
                agents: self.agents,
            });
        }
        let pos =
            |v: &[(i32, i32)]| -> Vec<Pos> { v.iter().map(|&(x, y)| Pos::new(x, y)).collect() };
        let (m, o) = (pos(modules), pos(obstacles));
        let cells: std::collections::HashSet<Pos> = m.iter().copied().collect();
        if cells.len() != n {
            return Err(StageError::SharedCell);
        }
        if o.iter().any(|p| cells.contains(p)) {
            return Err(StageError::OnObstacle);
        }
        let lattice = Lattice::new(m, o);
        if !lattice.is_connected() {
            return Err(StageError::NotConnected);
        }
        self.core.set_robot(lattice, seed);
        Ok(())
    }

    fn send_rng(&mut self) -> Result<(), WorldError> {
        let msg = WorldToCoordinator::Rng {
            rng: rng::save_state(self.core.rng()),
        };
        Ok(self.tell_coordinator(&msg)?)
    }
}

/// Why the world refused an IGAPS stage's robot.
#[derive(Debug, thiserror::Error)]
enum StageError {
    #[error("{n} modules, the swarm has 1..={agents} agents")]
    Size { n: usize, agents: u32 },
    #[error("two modules in one cell")]
    SharedCell,
    #[error("a module on an obstacle")]
    OnObstacle,
    #[error("the robot is not face-connected")]
    NotConnected,
}
