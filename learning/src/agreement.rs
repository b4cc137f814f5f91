//! Learning by agreement in the in-process engine: at an episode's end every living
//! module runs its agreement session (`agent::agreement`) with its face neighbours of the
//! final lattice, the messages passed in memory round by round, and updates its own
//! learner from its own estimates. The swarm's agents run the same sessions over the
//! transport, so a synchronous swarm run equals the engine's bit for bit.

use agent::agreement::agree_all;
use agent::Learner;
use shared::config::AgreementSpec;
use world::episode::EpisodeCore;

/// The agreement and the updates of the episode just played; returns the messages the
/// modules sent each other.
pub(crate) fn update(
    spec: AgreementSpec,
    episode: u32,
    core: &EpisodeCore,
    learners: &mut [Learner],
) -> u64 {
    let contacts: Vec<(u32, i64, Vec<u32>)> = world::contact::contacts(core)
        .into_iter()
        .map(|c| (c.module, c.displacement, c.neighbours))
        .collect();
    let own: Vec<agent::SparseCounts> = learners.iter().map(|l| l.episode_counts()).collect();
    let sessions = agree_all(spec, episode, &contacts, |id| own[id as usize].clone());
    let mut sent = 0;
    for s in &sessions {
        let id = s.me() as usize;
        s.update(&mut learners[id], &own[id]);
        sent += s.sent;
    }
    sent
}

#[cfg(test)]
mod tests {
    use crate::engine::{Engine, EpisodeResult};
    use shared::config::{AgreementShare, AgreementSpec, Algorithm, Learning, RunConfig};

    fn cfg(algorithm: Algorithm, modules: u32, episodes: u32, learning: Learning) -> RunConfig {
        let mut c = RunConfig::default();
        c.algorithm = algorithm;
        c.robot.modules = Some(modules);
        c.episodes = episodes;
        c.seed = 21;
        c.learning = learning;
        if algorithm == Algorithm::Llgaps {
            c.features = Some("moore2-144".into());
        }
        c
    }

    fn with(mut c: RunConfig, rounds: u32, share: AgreementShare) -> RunConfig {
        c.learning = Learning::Agreement;
        c.agreement = Some(AgreementSpec { rounds, share });
        c
    }

    fn run(c: &RunConfig) -> (Vec<EpisodeResult>, Engine) {
        let mut e = Engine::new(c).expect("engine");
        let r = (0..c.episodes).map(|_| e.run_episode()).collect();
        (r, e)
    }

    fn max_diff(a: &[f64], b: &[f64]) -> f64 {
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f64::max)
    }

    /// With many rounds, sharing experience, every module's parameters stay within
    /// rounding of the pooled learner's, and the curve is the pooled curve (GAPS and
    /// LLGAPS).
    #[test]
    fn with_many_rounds_agreement_matches_pooled_learning() {
        for algorithm in [Algorithm::Gaps, Algorithm::Llgaps] {
            let pooled = cfg(algorithm, 6, 40, Learning::Pooled);
            let (want, p) = run(&pooled);
            let (got, a) = run(&with(pooled.clone(), 300, AgreementShare::Experience));
            assert_eq!(got, want, "{algorithm:?}");
            let theta = p.policy_of(0).as_dyn().params();
            for id in 0..6 {
                let d = max_diff(a.policy_of(id).as_dyn().params(), theta);
                assert!(d < 1e-6, "{algorithm:?} module {id}: {d}");
            }
            assert!(a.agreement_messages > 0);
        }
    }

    /// Few rounds leave the modules' parameters apart; no rounds sharing experience is
    /// independent learning with each module's own displacement as its reward.
    #[test]
    fn few_rounds_drift_apart_and_messages_are_counted() {
        let base = cfg(Algorithm::Gaps, 6, 30, Learning::Pooled);
        let (_, a) = run(&with(base.clone(), 2, AgreementShare::Experience));
        assert_ne!(
            a.policy_of(0).as_dyn().params(),
            a.policy_of(1).as_dyn().params()
        );
        // Messages of the last episode: 2 rounds x the sum of the degrees.
        let degrees: u64 = world::contact::contacts(a.core())
            .iter()
            .map(|c| c.neighbours.len() as u64)
            .sum();
        assert_eq!(a.agreement_messages, 2 * degrees);
        let (_, z) = run(&with(base, 0, AgreementShare::Experience));
        assert_eq!(z.agreement_messages, 0);
    }

    #[test]
    fn agreement_runs_are_deterministic_and_learn_reward_only_too() {
        let c = with(
            cfg(Algorithm::Gaps, 6, 1500, Learning::Pooled),
            8,
            AgreementShare::Reward,
        );
        let (a, _) = run(&c);
        assert_eq!(a, run(&c).0);
        let first: f64 = a[..100].iter().map(|e| e.reward).sum::<f64>() / 100.0;
        let last: f64 = a[a.len() - 100..].iter().map(|e| e.reward).sum::<f64>() / 100.0;
        assert!(last > first + 2.0, "first {first}, last {last}");
    }
}
