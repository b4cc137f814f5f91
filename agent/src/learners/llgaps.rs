//! Log-linear GAPS: the preferences a weighted sum of a feature set's features, from
//! theta = 0 (docs/MODEL.md, "LLGAPS"; the feature sets: `crate::features`).

use super::kind::InitError;
use super::kind::LearnerKind;
use crate::features;
use crate::policy::LogLinearPolicy;
use crate::AnyPolicy;
use shared::config::RunConfig;

pub struct Llgaps;

impl LearnerKind for Llgaps {
    fn label(&self) -> &'static str {
        "LLGAPS"
    }

    fn complete(&self, cfg: &mut RunConfig) {
        if cfg.features.is_none() {
            cfg.features = Some(features::default_for(cfg.observation, cfg.actions).to_string());
        }
    }

    /// The feature set's learning rate, the one the experiments use.
    fn default_alpha(&self, cfg: &RunConfig) -> f64 {
        match &cfg.features {
            Some(f) => features::default_alpha(f),
            None => shared::config::DEFAULT_ALPHA,
        }
    }

    fn initial_policy(&self, cfg: &RunConfig) -> Result<AnyPolicy, InitError> {
        let obs = cfg.observation;
        let name = cfg
            .features
            .clone()
            .unwrap_or_else(|| features::default_for(obs, cfg.actions).to_string());
        let fs = features::by_name(&name).ok_or(InitError::UnknownFeatures(name.clone()))?;
        if fs.observation != obs {
            return Err(InitError::FeatureMismatch {
                set: name,
                set_obs: fs.observation.name(),
                run_obs: obs.name(),
            });
        }
        if fs.actions != cfg.actions.count() {
            return Err(InitError::ActionMismatch {
                set: name,
                set_actions: fs.actions,
                run_actions: cfg.actions.count(),
            });
        }
        Ok(AnyPolicy::LogLinear(LogLinearPolicy::zeros(
            std::sync::Arc::new(fs),
        )))
    }

    /// Features cost about half as much again per step as a table lookup (measured in
    /// the experiments' run times).
    fn relative_cost(&self) -> f64 {
        1.5
    }
}
