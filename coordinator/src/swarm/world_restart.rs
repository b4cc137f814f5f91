//! A world-server that died mid-run (`--world-restarts N`, default 3): the coordinator
//! stops the agents, starts every process of the run again and puts them in the state of
//! the last checkpoint it took, as `--resume` would, and the run loop cuts the curve back
//! to that checkpoint and goes on. The episodes after the checkpoint are played again from
//! the same state with the same streams, so a synchronous run's `curve.csv` is the one it
//! would have written without the failure. With the budget spent, or before the first
//! checkpoint, the run stops with the world-server's error (continue it with `--resume`).

use super::driver::Driver;
use super::inbox::WorldDied;
use super::nodes::{NodeEvent, Nodes};
use super::run::bring_up;
use anyhow::Result;
use learning::curve::CurveMark;
use learning::igaps::StagePlan;
use learning::run_loop::Progress;
use shared::transport::{Peer, Transport};
use std::time::{Duration, Instant};

impl<T: Transport, N: Nodes> Driver<T, N> {
    /// After `err`: if it is the world-server's death and the budget allows, every process
    /// of the run started again in the state of the last checkpoint, `p` cut back to it
    /// (`plan`: its IGAPS stage too); the checkpoint's curve mark. `None`: the run stops
    /// with `err`.
    pub(super) fn restart_world(
        &mut self,
        err: &anyhow::Error,
        plan: Option<&StagePlan>,
        p: &mut Progress,
    ) -> Result<Option<CurveMark>> {
        let Some(died) = err.chain().find_map(|e| e.downcast_ref::<WorldDied>()) else {
            return Ok(None);
        };
        let mut status = died.status.clone();
        let Some(ck) = self.last_checkpoint.clone() else {
            eprintln!("coordinator: the world-server died before the run's first checkpoint: nothing to restart it from");
            return Ok(None);
        };
        let done = ck.episodes_done as usize;
        loop {
            if self.world_restarts >= self.opts.world_restarts {
                if self.opts.world_restarts > 0 {
                    eprintln!(
                        "coordinator: the world-server died again; its {} restarts (--world-restarts) are spent",
                        self.opts.world_restarts
                    );
                }
                return Ok(None);
            }
            if self.interrupted {
                return Ok(None);
            }
            self.world_restarts += 1;
            let k = self.world_restarts;
            let t0 = Instant::now();
            eprintln!(
                "coordinator: the world-server died ({status}) in episode {}; starting the run's processes again from the checkpoint after episode {done} (world-server restart {k} of {})",
                p.done(),
                self.opts.world_restarts
            );
            tracing::warn!(
                episode = p.done(),
                checkpoint = done,
                restart = k,
                "world-server died: {status}"
            );
            self.stop_agents(Duration::from_secs(5));
            if let Err(e) = self.t.clear_dead_peers() {
                tracing::warn!(error = %e, "cleanup of dead peers failed");
            }
            let (q, boundary) = Progress::of(plan, p.rows[..done].to_vec())?;
            // The episodes after the checkpoint are played again: their learning messages too.
            self.traffic.rows.retain(|r| (r.episode as usize) < done);
            *p = q;
            let label = format!(".world-restart-{k}");
            match bring_up(self, plan, p.stage, Some(&ck), boundary, &label) {
                Ok(()) => {
                    eprintln!(
                        "coordinator: the run goes on from episode {done} ({:.2} s to start it again)",
                        t0.elapsed().as_secs_f64()
                    );
                    return Ok(Some(ck.curve));
                }
                // Died again while it started: once more, within the budget.
                Err(e) => match e.chain().find_map(|c| c.downcast_ref::<WorldDied>()) {
                    Some(again) => status = again.status.clone(),
                    None => {
                        return Err(e.context(
                            "starting the run's processes again after the world-server died",
                        ))
                    }
                },
            }
        }
    }

    /// Tells every living agent to stop and waits up to `grace` for them to end; kills
    /// the rest; drops what they had sent.
    fn stop_agents(&mut self, grace: Duration) {
        let mut left: Vec<u32> = self.living().collect();
        for &i in &left {
            self.unwatch(i);
        }
        self.shutdown_agents();
        let mut killed = false;
        let mut started = Instant::now();
        while !left.is_empty() {
            while let Some(ev) = self.nodes.next_event() {
                match ev {
                    NodeEvent::Exited {
                        who: Peer::Agent(i),
                        instance,
                        ..
                    } if self.nodes.instance(Peer::Agent(i)) == Some(instance) => {
                        left.retain(|&j| j != i);
                    }
                    NodeEvent::Interrupted => {
                        self.interrupted = true;
                        self.interrupted_at.get_or_insert_with(Instant::now);
                    }
                    _ => {}
                }
            }
            if started.elapsed() > grace {
                if killed {
                    tracing::warn!(?left, "agents still not gone after they were killed");
                    break;
                }
                tracing::warn!(?left, "agents did not stop in {grace:?}; killing them");
                for &i in &left {
                    self.nodes.kill(Peer::Agent(i));
                }
                killed = true;
                started = Instant::now();
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        // Whatever the old processes sent and the coordinator has not read.
        while let Ok(Some(_)) = self.t.recv(Duration::ZERO) {}
    }
}
