//! Incremental GAPS: GAPS's table learned on a robot that grows stage by stage, from 2
//! modules to the target (docs/MODEL.md, "IGAPS stages"; the stages are run by the
//! coordinator's stage plan from `cfg.igaps`).

use super::kind::InitError;
use super::kind::LearnerKind;
use crate::AnyPolicy;
use shared::config::RunConfig;

pub struct Igaps;

impl LearnerKind for Igaps {
    fn label(&self) -> &'static str {
        "IGAPS"
    }

    fn initial_policy(&self, cfg: &RunConfig) -> Result<AnyPolicy, InitError> {
        super::gaps::Gaps.initial_policy(cfg)
    }

    fn staged(&self) -> bool {
        true
    }
}
