//! The policy a module starts from, as a run's configuration asks for it.

use crate::AnyPolicy;
use shared::config::RunConfig;

pub use crate::learners::kind::InitError;

/// The policy every module starts from under `cfg` (theta = 0, or a fixed policy's
/// table): its learner's ([`crate::learners`]).
pub fn initial_policy(cfg: &RunConfig) -> Result<AnyPolicy, InitError> {
    crate::learners::of(cfg.algorithm).initial_policy(cfg)
}

/// Why a module's starting policy cannot be had.
#[derive(Debug, thiserror::Error)]
pub enum StartPolicyError {
    #[error(transparent)]
    Init(#[from] InitError),
    #[error(transparent)]
    File(#[from] shared::policy_file::PolicyFileError),
}

/// The policy a module starts from: the one in `file` (which must fit the run), or the
/// configuration's initial one.
pub fn start_policy(
    cfg: &RunConfig,
    file: Option<&std::path::Path>,
) -> Result<AnyPolicy, StartPolicyError> {
    let Some(p) = file else {
        return Ok(initial_policy(cfg)?);
    };
    let name = p.display().to_string();
    let f = shared::policy_file::PolicyFile::load(p)?;
    f.expect_shape(cfg.observation, cfg.actions.count() as u16, &name)?;
    Ok(AnyPolicy::from_file(&f, &name)?)
}
