//! A module's mind: its policy, its learner, and the hand-coded baseline (model.md §6).
//!
//! The same code runs inside the in-process engine (all modules in one process) and inside
//! each `agent` process of the distributed swarm, whose side of the protocol is [`node`].

pub mod agreement;
pub mod cli;
pub mod counts;
pub mod features;
pub mod handcoded;
pub mod init;
pub mod learner;
pub mod learners;
pub mod node;
pub mod policy;
pub mod reference_gait;
pub mod sampler;

pub use counts::{Counts, SparseCounts};
pub use learner::Learner;
pub use policy::{AnyPolicy, Policy};
pub use sampler::Sampler;
