//! `coordinator experiment remedies` (issue 24): what makes a large robot learn. At each
//! robot size, GAPS with the robot's reward (the seeds' learner, the reference of the
//! tests) against the remedies, each one learner setting: a reward baseline, each
//! module's own displacement as its reward, its neighbourhood's, the two together;
//! IGAPS with its default stages; GAPS and IGAPS under a rising temperature (lin-0.5-5),
//! IGAPS also with that schedule restarted at each stage; at the largest size also
//! learning by agreement (K = 4, sharing experience) and
//! independent learners on their own displacement. Beside them, the references: the
//! reference gait (`--algorithm reference`), the hand-coded policy and the random one.

use super::plan::{base, baselines_for, condition, experiment_igaps, modules_spec, Condition};
use shared::config::{AgreementShare, AgreementSpec, Algorithm, Learning, RewardSignal};
use shared::ObservationModel;

/// The label of the reference condition.
pub const ROBOT_REWARD: &str = "GAPS";

/// The baseline's step of the remedy (a running mean over about 100 episodes).
pub const BASELINE_STEP: f64 = 0.01;

/// The rising schedule under which IGAPS's temperature restart is measured.
pub const RISING: &str = "lin-0.5-5";

/// Agreement rounds at the largest size (each round costs a message per neighbour pair:
/// K = 16 at 70 modules takes about 5 minutes a run of 20,000 episodes here).
pub const AGREEMENT_ROUNDS: u32 = 4;

/// The conditions and baselines at each of `modules`.
pub fn conditions(modules: &[u32], episodes: u32) -> (Vec<Condition>, Vec<Condition>) {
    let moore = ObservationModel::Moore2;
    let largest = modules.iter().copied().max().unwrap_or(0);
    let mut conditions = Vec::new();
    let mut baselines = Vec::new();
    for &n in modules {
        let g = format!("{n} modules");
        let gaps = || base(Algorithm::Gaps, modules_spec(n), moore, episodes);
        let mut add = |key: &str, label: &str, c| {
            conditions.push(condition(format!("{key}-{n}"), label, &g, n, c));
        };
        add("gaps", ROBOT_REWARD, gaps());
        let mut c = gaps();
        c.reward.baseline = BASELINE_STEP;
        add("gaps-baseline", "GAPS, baseline", c);
        let mut c = gaps();
        c.reward.signal = RewardSignal::Own;
        add("gaps-own", "GAPS, own reward", c);
        let mut c = gaps();
        c.reward.signal = RewardSignal::Neighbourhood;
        add("gaps-neighbourhood", "GAPS, neighbourhood reward", c);
        let mut c = gaps();
        c.reward.signal = RewardSignal::Own;
        c.reward.baseline = BASELINE_STEP;
        add("gaps-own-baseline", "GAPS, own reward, baseline", c);
        let mut ig = base(Algorithm::Igaps, modules_spec(n), moore, episodes);
        ig.igaps = Some(experiment_igaps(n, episodes));
        add("igaps", "IGAPS", ig.clone());
        // A restart matters only for a schedule that changes: beta rising 0.5 to 5.
        let rising = super::plan::parse_schedule(RISING).expect("a valid schedule");
        let mut c = gaps();
        c.beta = rising;
        add("gaps-rising", "GAPS, beta lin-0.5-5", c);
        ig.beta = rising;
        add("igaps-rising", "IGAPS, beta lin-0.5-5", ig.clone());
        if let Some(s) = ig.igaps.as_mut() {
            s.restart_temperature = true;
        }
        add(
            "igaps-rising-restart",
            "IGAPS, beta lin-0.5-5 restarted per stage",
            ig,
        );
        if n == largest {
            let mut c = gaps();
            c.learning = Learning::Agreement;
            c.agreement = Some(AgreementSpec {
                rounds: AGREEMENT_ROUNDS,
                share: AgreementShare::Experience,
            });
            add("agree-k4", "agreement experience K=4", c);
            let mut c = gaps();
            c.learning = Learning::Independent;
            c.reward.signal = RewardSignal::Own;
            add("independent-own", "independent, own reward", c);
        }
        let mut r = base(
            Algorithm::Reference,
            modules_spec(n),
            moore,
            super::plan::BASELINE_EPISODES,
        );
        r.alpha = 0.0;
        baselines.push(Condition {
            baseline: true,
            ..condition(format!("reference-{n}"), REFERENCE, &g, n, r)
        });
        baselines.extend(baselines_for(&n.to_string(), &g, n, modules_spec(n), moore));
    }
    (conditions, baselines)
}

/// The label of the reference gait among the baselines.
pub const REFERENCE: &str = "reference gait";

#[cfg(test)]
mod tests {
    use super::*;
    use learning::engine::Engine;

    fn mean_reward(c: &shared::config::RunConfig, episodes: u32) -> f64 {
        let mut e = Engine::new(c).expect("engine");
        (0..episodes).map(|_| e.run_episode().reward).sum::<f64>() / f64::from(episodes)
    }

    /// The plan has every remedy at every size and the extra learners at the largest
    /// only; its reference baseline is the reference gait (a learner of its own, run by
    /// the engine like any other), faster than the hand-coded policy at 6 and 20 modules.
    #[test]
    fn the_plan_and_its_reference() {
        let (conds, base) = conditions(&[6, 20], 100);
        assert_eq!(conds.iter().filter(|c| c.modules == 6).count(), 9);
        assert_eq!(conds.iter().filter(|c| c.modules == 20).count(), 11);
        assert!(conds.iter().all(|c| c.cfg.validate().is_ok()));
        for n in [6, 20] {
            let r = base
                .iter()
                .find(|c| c.label == REFERENCE && c.modules == n)
                .expect("reference");
            assert_eq!(r.cfg.algorithm, Algorithm::Reference);
            let h = base
                .iter()
                .find(|c| c.label == super::super::plan::HANDCODED && c.modules == n)
                .expect("hand-coded");
            let (mut rc, mut hc) = (r.cfg.clone(), h.cfg.clone());
            rc.seed = 5;
            hc.seed = 5;
            assert!(mean_reward(&rc, 20) > mean_reward(&hc, 20), "{n} modules");
        }
    }
}
