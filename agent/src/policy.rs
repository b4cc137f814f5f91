//! Stochastic reactive policies over a finite observation space.

use crate::counts::SparseCounts;
use crate::features::FeatureSet;
use shared::policy_file::{PolicyFile, PolicyFileError, Representation};
use shared::ObservationModel;

/// A policy pi(a | o) = exp(beta * pref(o, a)) / sum_a' exp(beta * pref(o, a')).
pub trait Policy {
    fn observation(&self) -> ObservationModel;
    fn actions(&self) -> usize;
    fn params(&self) -> &[f64];
    fn params_mut(&mut self) -> &mut [f64];

    /// The preferences pref(o, a) for every action of observation `o`.
    fn preferences(&self, o: u32, out: &mut [f64]);

    /// pi(. | o) at temperature beta.
    fn probabilities(&self, o: u32, beta: f64, out: &mut [f64]) {
        self.preferences(o, out);
        softmax_in_place(out, beta);
    }

    /// The GAPS step: for every parameter k,
    /// `theta_k += scale * sum_{o,a} N(o,a) * (dpref(o,a)/dtheta_k - sum_a' pi(a'|o) dpref(o,a')/dtheta_k)`,
    /// with pi computed from the parameters before the step (`scale` = alpha * R).
    fn gaps_step(&mut self, counts: &SparseCounts, beta: f64, scale: f64);
}

/// In-place softmax of `beta * x`, with the maximum subtracted for stability.
pub fn softmax_in_place(x: &mut [f64], beta: f64) {
    let m = x.iter().fold(f64::NEG_INFINITY, |m, v| m.max(beta * v));
    let mut z = 0.0;
    for v in x.iter_mut() {
        *v = (beta * *v - m).exp();
        z += *v;
    }
    for v in x.iter_mut() {
        *v /= z;
    }
}

/// A lookup table: one parameter theta(o, a) per observation and action.
#[derive(Clone, Debug, PartialEq)]
pub struct TablePolicy {
    pub observation: ObservationModel,
    pub actions: usize,
    pub theta: Vec<f64>,
}

impl TablePolicy {
    /// theta = 0: the uniform random policy.
    pub fn zeros(observation: ObservationModel, actions: usize) -> TablePolicy {
        TablePolicy {
            observation,
            actions,
            theta: vec![0.0; observation.count() * actions],
        }
    }
}

impl Policy for TablePolicy {
    fn observation(&self) -> ObservationModel {
        self.observation
    }
    fn actions(&self) -> usize {
        self.actions
    }
    fn params(&self) -> &[f64] {
        &self.theta
    }
    fn params_mut(&mut self) -> &mut [f64] {
        &mut self.theta
    }
    fn preferences(&self, o: u32, out: &mut [f64]) {
        let a = self.actions;
        out.copy_from_slice(&self.theta[o as usize * a..(o as usize + 1) * a]);
    }
    fn gaps_step(&mut self, counts: &SparseCounts, beta: f64, scale: f64) {
        let a = self.actions;
        let mut pi = vec![0.0; a];
        for (o, row) in counts.rows() {
            self.probabilities(o, beta, &mut pi);
            let n_o: u32 = row.iter().sum();
            let th = &mut self.theta[o as usize * a..(o as usize + 1) * a];
            for k in 0..a {
                th[k] += scale * (f64::from(row[k]) - pi[k] * f64::from(n_o));
            }
        }
    }
}

/// A log-linear policy: pref(o, a) = Phi(a, o) . theta over a binary feature set.
#[derive(Clone, Debug)]
pub struct LogLinearPolicy {
    pub features: std::sync::Arc<FeatureSet>,
    pub theta: Vec<f64>,
}

impl LogLinearPolicy {
    pub fn zeros(features: std::sync::Arc<FeatureSet>) -> LogLinearPolicy {
        let n = features.len();
        LogLinearPolicy {
            features,
            theta: vec![0.0; n],
        }
    }
}

impl Policy for LogLinearPolicy {
    fn observation(&self) -> ObservationModel {
        self.features.observation
    }
    fn actions(&self) -> usize {
        self.features.actions
    }
    fn params(&self) -> &[f64] {
        &self.theta
    }
    fn params_mut(&mut self) -> &mut [f64] {
        &mut self.theta
    }
    fn preferences(&self, o: u32, out: &mut [f64]) {
        for (a, v) in out.iter_mut().enumerate() {
            *v = self
                .features
                .active(o, a)
                .iter()
                .map(|&k| self.theta[k as usize])
                .sum();
        }
    }
    fn gaps_step(&mut self, counts: &SparseCounts, beta: f64, scale: f64) {
        let a = self.features.actions;
        let mut pi = vec![0.0; a];
        let mut grad = vec![0.0; self.theta.len()];
        for (o, row) in counts.rows() {
            self.probabilities(o, beta, &mut pi);
            let n_o: f64 = row.iter().map(|&c| f64::from(c)).sum();
            for b in 0..a {
                // N(o,b) phi(b,o) - N(o) pi(b|o) phi(b,o), feature by feature.
                let w = f64::from(row[b]) - n_o * pi[b];
                if w != 0.0 {
                    for &k in self.features.active(o, b) {
                        grad[k as usize] += w;
                    }
                }
            }
        }
        for (t, g) in self.theta.iter_mut().zip(grad) {
            *t += scale * g;
        }
    }
}

/// A deterministic policy: one fixed action per observation (the hand-coded baseline).
#[derive(Clone, Debug, PartialEq)]
pub struct FixedPolicy {
    pub observation: ObservationModel,
    pub actions: usize,
    /// The action of each observation.
    pub choice: Vec<u8>,
    /// The table view (1 for the chosen action, 0 else), for `params`.
    table: Vec<f64>,
}

impl FixedPolicy {
    pub fn new(observation: ObservationModel, actions: usize, choice: Vec<u8>) -> FixedPolicy {
        let mut table = vec![0.0; choice.len() * actions];
        for (o, &c) in choice.iter().enumerate() {
            table[o * actions + c as usize] = 1.0;
        }
        FixedPolicy {
            observation,
            actions,
            choice,
            table,
        }
    }
}

impl Policy for FixedPolicy {
    fn observation(&self) -> ObservationModel {
        self.observation
    }
    fn actions(&self) -> usize {
        self.actions
    }
    fn params(&self) -> &[f64] {
        &self.table
    }
    fn params_mut(&mut self) -> &mut [f64] {
        &mut self.table
    }
    fn preferences(&self, o: u32, out: &mut [f64]) {
        let a = self.actions;
        out.copy_from_slice(&self.table[o as usize * a..(o as usize + 1) * a]);
    }
    fn probabilities(&self, o: u32, _beta: f64, out: &mut [f64]) {
        self.preferences(o, out);
    }
    fn gaps_step(&mut self, _: &SparseCounts, _: f64, _: f64) {}
}

/// Any of the policies, as a value (cloneable, saveable).
#[derive(Clone, Debug)]
pub enum AnyPolicy {
    Table(TablePolicy),
    LogLinear(LogLinearPolicy),
    Fixed(FixedPolicy),
}

impl AnyPolicy {
    pub fn as_dyn(&self) -> &dyn Policy {
        match self {
            AnyPolicy::Table(p) => p,
            AnyPolicy::LogLinear(p) => p,
            AnyPolicy::Fixed(p) => p,
        }
    }

    pub fn as_dyn_mut(&mut self) -> &mut dyn Policy {
        match self {
            AnyPolicy::Table(p) => p,
            AnyPolicy::LogLinear(p) => p,
            AnyPolicy::Fixed(p) => p,
        }
    }

    /// The policy as a file (`beta` and `note` are recorded for the reader).
    pub fn to_file(&self, beta: f64, note: &str) -> PolicyFile {
        let p = self.as_dyn();
        PolicyFile {
            observation: p.observation(),
            actions: p.actions() as u16,
            representation: match self {
                AnyPolicy::LogLinear(l) => Representation::Features {
                    set: l.features.name.clone(),
                },
                AnyPolicy::Table(_) => Representation::Table,
                AnyPolicy::Fixed(_) => Representation::Deterministic,
            },
            params: p.params().to_vec(),
            beta,
            note: note.to_string(),
        }
    }

    /// A policy from a file; feature files need their feature set, looked up by name.
    pub fn from_file(f: &PolicyFile, path: &str) -> Result<AnyPolicy, PolicyFileError> {
        let a = usize::from(f.actions);
        match &f.representation {
            Representation::Table => Ok(AnyPolicy::Table(TablePolicy {
                observation: f.observation,
                actions: a,
                theta: f.params.clone(),
            })),
            Representation::Deterministic => {
                let mut choice = Vec::with_capacity(f.observation.count());
                for (o, row) in f.params.chunks(a).enumerate() {
                    let ones = row.iter().filter(|&&v| v == 1.0).count();
                    let zeros = row.iter().filter(|&&v| v == 0.0).count();
                    let Some(c) = row
                        .iter()
                        .position(|&v| v == 1.0)
                        .filter(|_| ones == 1 && zeros == a - 1)
                    else {
                        return Err(PolicyFileError::Mismatch {
                            path: path.to_string(),
                            detail: format!(
                                "deterministic policy: row of observation {o} is not one-hot"
                            ),
                        });
                    };
                    choice.push(c as u8);
                }
                Ok(AnyPolicy::Fixed(FixedPolicy::new(f.observation, a, choice)))
            }
            Representation::Features { set } => {
                let fs =
                    crate::features::by_name(set).ok_or_else(|| PolicyFileError::Mismatch {
                        path: path.to_string(),
                        detail: format!("unknown feature set {set:?}"),
                    })?;
                if fs.len() != f.params.len()
                    || fs.observation != f.observation
                    || fs.actions != usize::from(f.actions)
                {
                    return Err(PolicyFileError::Mismatch {
                        path: path.to_string(),
                        detail: format!(
                            "feature set {set:?} has {} parameters over {} x {} actions, the file {} over {} x {}",
                            fs.len(),
                            fs.observation.name(),
                            fs.actions,
                            f.params.len(),
                            f.observation.name(),
                            f.actions
                        ),
                    });
                }
                Ok(AnyPolicy::LogLinear(LogLinearPolicy {
                    features: std::sync::Arc::new(fs),
                    theta: f.params.clone(),
                }))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::counts::Counts;

    fn small_case() -> (TablePolicy, SparseCounts) {
        let mut p = TablePolicy::zeros(ObservationModel::VonNeumann, 9);
        for (i, t) in p.theta.iter_mut().enumerate() {
            *t = ((i * 37 % 11) as f64 - 5.0) * 0.1;
        }
        let mut c = Counts::new(16, 9);
        for (o, a) in [(3, 1), (3, 1), (3, 4), (7, 8), (0, 0), (15, 2), (3, 0)] {
            c.record(o, a);
        }
        (p, c.to_sparse())
    }

    /// sum over the counted steps of log pi(a|o).
    fn log_likelihood(p: &dyn Policy, c: &SparseCounts, beta: f64) -> f64 {
        let mut pi = vec![0.0; p.actions()];
        let mut s = 0.0;
        for (o, row) in c.rows() {
            p.probabilities(o, beta, &mut pi);
            for (a, &n) in row.iter().enumerate() {
                s += f64::from(n) * pi[a].ln();
            }
        }
        s
    }

    #[test]
    fn probabilities_sum_to_one() {
        let (p, _) = small_case();
        let mut pi = vec![0.0; 9];
        for beta in [0.0, 0.5, 1.0, 7.0, 300.0] {
            for o in 0..16 {
                p.probabilities(o, beta, &mut pi);
                let s: f64 = pi.iter().sum();
                assert!((s - 1.0).abs() < 1e-12, "{s}");
                assert!(pi.iter().all(|v| *v >= 0.0));
            }
        }
    }

    #[test]
    fn gaps_update_is_the_numerical_gradient_of_log_likelihood() {
        let (p, c) = small_case();
        assert_step_is_the_gradient(&p, &c, 1.7);
    }

    /// One GAPS step with scale 1 adds the gradient of the log-likelihood, divided by
    /// beta, to the parameters: compare with central differences.
    fn assert_step_is_the_gradient<P: Policy + Clone>(p: &P, c: &SparseCounts, beta: f64) {
        let mut q = p.clone();
        q.gaps_step(c, beta, 1.0);
        let h = 1e-6;
        for k in 0..p.params().len() {
            let mut plus = p.clone();
            plus.params_mut()[k] += h;
            let mut minus = p.clone();
            minus.params_mut()[k] -= h;
            let numeric =
                (log_likelihood(&plus, c, beta) - log_likelihood(&minus, c, beta)) / (2.0 * h);
            let analytic = (q.params()[k] - p.params()[k]) * beta;
            assert!(
                (numeric - analytic).abs() < 1e-6,
                "parameter {k}: {numeric} vs {analytic}"
            );
        }
    }

    #[test]
    fn log_linear_update_is_the_numerical_gradient() {
        let fs = std::sync::Arc::new(crate::features::by_name("moore2-144").expect("set"));
        let mut p = LogLinearPolicy::zeros(fs);
        for (i, t) in p.theta.iter_mut().enumerate() {
            *t = ((i * 13 % 7) as f64 - 3.0) * 0.2;
        }
        let mut c = Counts::new(256, 9);
        for (o, a) in [
            (0b111, 1),
            (0b1110_0000, 4),
            (255, 8),
            (0, 2),
            (0b0001_1100, 3),
        ] {
            c.record(o, a);
        }
        assert_step_is_the_gradient(&p, &c.to_sparse(), 0.8);
    }

    #[test]
    fn indicator_features_reproduce_the_table_exactly() {
        let (mut table, c) = small_case();
        let fs = std::sync::Arc::new(FeatureSet::indicators(ObservationModel::VonNeumann, 9));
        let mut ll = LogLinearPolicy::zeros(fs);
        ll.theta.copy_from_slice(&table.theta);
        for round in 0..5 {
            table.gaps_step(&c, 1.3, 0.7 + round as f64);
            ll.gaps_step(&c, 1.3, 0.7 + round as f64);
            assert_eq!(table.theta, ll.theta);
        }
    }

    #[test]
    fn file_round_trip_of_each_policy() {
        let (p, _) = small_case();
        let any = AnyPolicy::Table(p.clone());
        let f = any.to_file(1.0, "gaps");
        let back = AnyPolicy::from_file(&f, "p").expect("loads");
        assert_eq!(back.as_dyn().params(), p.theta.as_slice());
        let fs = std::sync::Arc::new(crate::features::by_name("moore2-144").expect("set"));
        let ll = AnyPolicy::LogLinear(LogLinearPolicy::zeros(fs));
        let f = ll.to_file(1.0, "llgaps");
        let back = AnyPolicy::from_file(&f, "p").expect("loads");
        assert_eq!(back.as_dyn().params().len(), 144);
        let mut bad = f.clone();
        bad.params.pop();
        assert!(AnyPolicy::from_file(&bad, "p").is_err());
    }
}
