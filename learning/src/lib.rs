//! The in-process learning and the run loop: the engine (the world and the agents' learners
//! in one process, `engine`), agreement between the modules' learners (`agreement`), IGAPS
//! stages (`igaps`), the one run loop the engine and the swarm both drive (`run_loop`,
//! `train`), checkpoints and their writer thread, the learning curve (`curve`), what a run
//! writes into its directory (`output`) and the lock on it (`run_lock`), its CSV files
//! with `csv` and serde (`table`), the engine's reference traces (`trace`), and the
//! command-line options of a run (`args`), shared by `coordinator train`, `coordinator
//! swarm` and the experiments.
//!
//! Above it: the crate `experiments` (plans, statistics, reports, plots) and the
//! `coordinator` binary with the swarm's driver.

pub mod agreement;
pub mod args;
pub mod checkpoint;
pub mod checkpoint_writer;
pub mod curve;
pub mod engine;
pub mod igaps;
pub mod output;
pub mod reward;
pub mod run_lock;
pub mod run_loop;
pub mod table;
pub mod trace;
pub mod train;
