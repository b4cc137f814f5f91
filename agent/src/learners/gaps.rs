//! GAPS with a lookup table: one parameter per observation and action, from theta = 0
//! (docs/MODEL.md, section 6).

use super::kind::InitError;
use super::kind::LearnerKind;
use crate::policy::TablePolicy;
use crate::AnyPolicy;
use shared::config::RunConfig;

pub struct Gaps;

impl LearnerKind for Gaps {
    fn label(&self) -> &'static str {
        "GAPS"
    }

    fn initial_policy(&self, cfg: &RunConfig) -> Result<AnyPolicy, InitError> {
        Ok(AnyPolicy::Table(TablePolicy::zeros(
            cfg.observation,
            cfg.actions.count(),
        )))
    }
}
