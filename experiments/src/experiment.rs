//! `coordinator experiment NAME`: the seeds' experiments, reproduced.
//!
//! Each experiment is a set of *conditions* (an algorithm on a robot), each run `--runs`
//! times with independent seeds, plus the hand-coded policy as a reference. Runs execute in
//! parallel on `--jobs` threads (default: the available cores) with one progress bar. Run
//! `r` of every condition uses the seed drawn from
//! `shared::rng::stream(--seed, Stream::Aux(r))` (common random numbers across conditions;
//! the runs of one condition are independent of each other).
//!
//! Experiments (defaults in [`Defaults`]):
//! - `fig2a`: 6 modules, GAPS vs IGAPS vs LLGAPS (144 features), hand-coded as a line: the
//!   smoothed average reward with standard-error bands (the seeds' Fig. 2a).
//! - `fig2b`: the convergence time (see `crate::convergence`) of the three algorithms
//!   against the number of modules (the seeds' Fig. 2b).
//! - `large`: 20 and 70 modules.
//! - `obstacles`: the terrains `world/terrains/steps.txt` and `wall.txt` with 3-state
//!   observations: table GAPS (59,049 parameters) vs LLGAPS (`moore3-288`).
//! - `async`: synchronous against asynchronous learning.
//! - `regime`: temperature schedules x GAPS, IGAPS, LLGAPS (`moore2-144` and
//!   `moore2-cells-144`) at 6 and 10 modules: where local optima appear.
//! - `igaps`: IGAPS's variants against GAPS at one schedule; `alpha`: LLGAPS's learning
//!   rate for a feature set.
//! - `agreement`: learning without a centre (`agreement.rs`): pooled vs independent vs
//!   learning by agreement at several K, reward only or with experience.
//!
//! Every run's final policy goes through the local-optimum detector (`crate::optimum`);
//! speed is the time to a common level (a share of the hand-coded reward) with runs that
//! never reach it censored (Kaplan-Meier, log-rank).
//!
//! Files of this module: `args` (the command line), `plan` (conditions), `pool` (the
//! threads that run them), `load` (reading runs back), `analysis` (the numbers),
//! `report` (CSVs, plots, text), `stats`, `survival`, `resample` (the statistics),
//! `provenance` (commit, dirty flag, command).
//!
//! Outputs in `--out` (default `runs/experiments/NAME`):
//! - `<condition>/run-<r>/`: each run's `curve.csv`, `run.toml`, `policy.bin`,
//!   `timings.csv` (and `stages.csv` for IGAPS);
//! - `runs.csv`: one row per run (final level, area under the curve, time to the level,
//!   the detector's class, seconds);
//! - `summary.csv`: one row per condition (means, standard errors, bootstrap intervals,
//!   Kaplan-Meier median time to the level, `stuck`: the runs that ended in a local
//!   optimum);
//! - `baselines.csv`: the hand-coded policy's mean reward per robot;
//! - `tests.csv`: the tests between the conditions of each group (Welch and Mann-Whitney
//!   on final reward and area, log-rank on the time to the level, Fisher on stuck counts),
//!   with Holm's correction over each family (one metric and test over the experiment);
//! - `curves.csv`: the plotted curves (mean and standard error of the smoothed reward);
//! - PNG plots (learning curves, survival curves), and `experiment.txt` (the commit, its
//!   dirty flag, the exact command, the settings and the wall-clock time).

pub mod agreement;
pub mod analysis;
pub mod args;
pub mod catalog;
pub mod load;
pub mod plan;
pub mod pool;
pub mod provenance;
pub mod remedies;
pub mod report;
pub mod resample;
pub mod stats;
pub mod survival;

pub use analysis::{analyze, band, Analysis, ConditionSummary, Reference};
pub use args::{Defaults, ExperimentArgs, ExperimentName};
pub use catalog::plan;
pub use load::load_plan;
pub use plan::{
    experiment_igaps, Condition, Plan, PlanOptions, BASELINE_EPISODES, HANDCODED, RANDOM, TERRAINS,
};
pub use pool::{execute, execute_plan, run_seed, RunOutcome};
pub use report::report;

use anyhow::{bail, Context, Result};
use learning::output::RunDir;
use shared::config::Algorithm;
use std::fmt::Write as _;
use std::path::PathBuf;
use std::time::Instant;

/// `coordinator experiment`.
pub fn run(args: ExperimentArgs) -> Result<()> {
    let d = Defaults::of(args.name);
    let runs = args.runs.unwrap_or(d.runs);
    let episodes = args.episodes.unwrap_or(d.episodes);
    if runs == 0 {
        bail!("--runs: must be at least 1");
    }
    if episodes == 0 {
        bail!("--episodes: must be at least 1");
    }
    let modules = args.modules.clone().unwrap_or(d.modules);
    if args.name == ExperimentName::Fig2a && modules.len() != 1 {
        bail!("--modules: fig2a takes one robot size");
    }
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("runs/experiments").join(args.name.name()));
    let jobs = args
        .jobs
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, usize::from))
        .max(1);
    if let Some(l) = args.level {
        if !(l > 0.0 && l.is_finite()) {
            bail!("--level: {l} is not a share above 0");
        }
    }
    let opts = PlanOptions {
        schedules: args.schedules.clone().unwrap_or_default(),
        features: args.features.clone(),
        alphas: args.alphas.clone().unwrap_or_default(),
    };
    let mut plan = plan(args.name, runs, episodes, args.seed, &modules, &opts)?;
    if let Some(l) = args.level {
        plan.level = l;
    }
    if let Some(a) = args.llgaps_alpha {
        if !a.is_finite() || a < 0.0 {
            bail!("--llgaps-alpha: {a} is not a finite number >= 0");
        }
        for c in plan
            .conditions
            .iter_mut()
            .filter(|c| c.cfg.algorithm == Algorithm::Llgaps)
        {
            c.cfg.alpha = a;
        }
    }
    if let (Some(e), false) = (args.execution, args.name == ExperimentName::Async) {
        for c in plan.conditions.iter_mut().chain(plan.baselines.iter_mut()) {
            c.cfg.execution = e;
            if e == shared::config::Execution::Async && c.cfg.async_spec.is_none() {
                c.cfg.async_spec = Some(Default::default());
            }
        }
    }
    tracing::info!(
        experiment = args.name.name(),
        runs,
        episodes,
        jobs,
        conditions = plan.conditions.len(),
        "starting"
    );
    let _lock = learning::run_lock::claim_experiment(&out, args.force, args.replot)?;
    if args.replot {
        let results = load_plan(&plan, &out)?;
        let text = report(&plan, &results, &out)?;
        print!("{text}");
        println!(
            "outputs (re-plotted from the saved runs) in {}",
            out.display()
        );
        return Ok(());
    }
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let t0 = Instant::now();
    let results = execute_plan(&plan, &out, jobs, true)?;
    let run_seconds = t0.elapsed().as_secs_f64();
    let mut text = report(&plan, &results, &out)?;
    if args.name == ExperimentName::Agreement {
        text.push_str(&agreement::report_messages(&plan, &out)?);
    }
    let seconds = t0.elapsed().as_secs_f64();
    let mut info = provenance::lines(&format!(
        "{} --runs {runs} --episodes {episodes} --seed {} --jobs {jobs} --modules {} --level {}{}{}",
        args.name.name(),
        args.seed,
        modules.iter().map(u32::to_string).collect::<Vec<_>>().join(","),
        plan.level,
        args.llgaps_alpha.map_or(String::new(), |a| format!(" --llgaps-alpha {a}")),
        if opts.schedules.is_empty() { String::new() } else { format!(" --schedules {}", opts.schedules.join(",")) },
    ));
    let _ = writeln!(
        info,
        "wall-clock: {seconds:.1} s (runs {run_seconds:.1} s, then CSVs and plots)"
    );
    let _ = writeln!(info, "convergence rule: {:?}", plan.rule);
    let _ = writeln!(info, "detector: {:?}", plan.detector);
    let _ = writeln!(
        info,
        "tuning and reporting: run r of every condition has the seed drawn from stream(--seed, Aux(r)); docs/RESULTS.md reports --seed 1 and tunes on --seed 1000"
    );
    info.push_str(&text);
    RunDir::create(&out)?.write("experiment.txt", info.as_bytes())?;
    print!("{info}");
    println!("outputs in {}", out.display());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::plan::{base, modules_spec};
    use super::report::test_pairs;
    use super::*;
    use learning::output::mean_reward;
    use learning::train::run_engine;
    use shared::config::RunConfig;
    use shared::ObservationModel;

    fn tiny(name: ExperimentName, modules: &[u32]) -> Plan {
        plan(name, 2, 60, 7, modules, &PlanOptions::default()).expect("plan")
    }

    #[test]
    fn async_plan_pairs_every_policy_sync_and_async() {
        use shared::config::Execution;
        let p = tiny(ExperimentName::Async, &[4, 6]);
        assert_eq!(p.conditions.len(), 12);
        for c in &p.conditions {
            let want = if c.key.contains("-async-") {
                Execution::Async
            } else {
                Execution::Sync
            };
            assert_eq!(c.cfg.execution, want, "{}", c.key);
            if c.key.starts_with("vn220") {
                assert_eq!(c.cfg.actions, shared::ActionSet::Async11);
                assert_eq!(c.cfg.observation, ObservationModel::VonNeumann);
            }
        }
        // Every condition builds its engine and runs.
        for c in &p.conditions {
            let mut e = learning::engine::Engine::new(&c.cfg).expect("engine");
            let r = e.run_episode();
            assert_eq!(r.modules, c.modules, "{}", c.key);
        }
    }

    #[test]
    fn plans_have_the_conditions_of_the_seeds() {
        let p = tiny(ExperimentName::Fig2a, &[6]);
        let keys: Vec<&str> = p.conditions.iter().map(|c| c.key.as_str()).collect();
        assert_eq!(keys, ["gaps-6", "igaps-6", "llgaps-6"]);
        assert_eq!(p.baselines[0].cfg.algorithm, Algorithm::Handcoded);
        let p = tiny(ExperimentName::Obstacles, &[]);
        assert!(p
            .conditions
            .iter()
            .all(|c| c.cfg.observation == ObservationModel::Moore3));
        assert_eq!(p.conditions.len(), 2 * TERRAINS.len());
        assert!(plan(
            ExperimentName::Fig2b,
            2,
            10,
            1,
            &[1],
            &PlanOptions::default()
        )
        .is_err());
        let r = tiny(ExperimentName::Regime, &[6]);
        assert_eq!(r.conditions.len(), 4 * plan::REGIME_SCHEDULES.len());
        assert!(r.conditions.iter().any(|c| c.cfg.beta
            == shared::config::BetaSchedule::exponential(1.0, 10.0)
            && c.cfg.features.as_deref() == Some("moore2-cells-144")));
        let i = tiny(ExperimentName::Igaps, &[6]);
        assert_eq!(i.conditions[0].label, "GAPS");
        assert!(i.conditions[1..]
            .iter()
            .all(|c| c.cfg.algorithm == Algorithm::Igaps
                && c.cfg.beta == plan::parse_schedule(plan::REGIME).expect("regime")));
    }

    #[test]
    fn terrains_parse_and_are_connected() {
        for (name, text) in TERRAINS {
            let l = world::parse_lattice(text, name).expect("terrain parses");
            assert!(l.is_connected(), "{name}");
            assert!(!l.obstacles().is_empty(), "{name}");
        }
    }

    #[test]
    fn igaps_schedules_end_at_the_target() {
        assert_eq!(experiment_igaps(6, 1000).sizes, vec![2, 4, 6]);
        assert_eq!(experiment_igaps(20, 1000).sizes, vec![2, 4, 8, 16, 20]);
        assert_eq!(
            experiment_igaps(70, 1000).sizes,
            vec![2, 4, 8, 16, 32, 64, 70]
        );
        assert_eq!(experiment_igaps(16, 1000).sizes, vec![2, 4, 8, 16]);
    }

    #[test]
    fn llgaps_with_indicator_features_is_gaps_exactly() {
        let mut g = RunConfig::default();
        g.episodes = 80;
        g.seed = 13;
        let mut l = g.clone();
        l.algorithm = Algorithm::Llgaps;
        l.features = Some("indicators-moore2".into());
        let (eg, rg) = run_engine(&g, |_, _| {}).expect("gaps");
        let (el, rl) = run_engine(&l, |_, _| {}).expect("llgaps");
        assert_eq!(rg, rl);
        assert_eq!(
            eg.policy_of(0).as_dyn().params(),
            el.policy_of(0).as_dyn().params()
        );
    }

    #[test]
    fn llgaps_learns_on_six_modules() {
        let mut c = base(
            Algorithm::Llgaps,
            modules_spec(6),
            ObservationModel::Moore2,
            1200,
        );
        c.seed = 3;
        let (_, rows) = run_engine(&c, |_, _| {}).expect("runs");
        let first = mean_reward(&rows[..100]);
        let last = mean_reward(&rows[rows.len() - 100..]);
        assert!(last > first + 3.0, "first {first}, last {last}");
    }

    #[test]
    fn a_tiny_experiment_runs_in_parallel_and_deterministically() {
        let p = tiny(ExperimentName::Fig2a, &[4]);
        let dir = std::env::temp_dir().join(format!("coordinator-exp-test-{}", std::process::id()));
        let a = execute_plan(&p, &dir.join("a"), 2, false).expect("runs");
        let b = execute_plan(&p, &dir.join("b"), 1, false).expect("runs");
        assert_eq!(a.len(), 5); // 3 conditions, 2 references
        for (x, y) in a.iter().zip(&b) {
            for (rx, ry) in x.iter().zip(y) {
                assert_eq!(rx.rewards, ry.rewards);
                assert_eq!(rx.seed, ry.seed);
            }
        }
        // Different runs of a condition have different seeds.
        assert_ne!(a[0][0].seed, a[0][1].seed);
        let text = report(&p, &a, &dir.join("a")).expect("report");
        let back = load_plan(&p, &dir.join("a")).expect("reads back");
        for (x, y) in a.iter().zip(&back) {
            for (rx, ry) in x.iter().zip(y) {
                assert_eq!(
                    (rx.seed, &rx.rewards, rx.target_from),
                    (ry.seed, &ry.rewards, ry.target_from)
                );
            }
        }
        assert!(text.contains(RANDOM));
        assert!(text.contains("GAPS"));
        for f in [
            "runs.csv",
            "summary.csv",
            "tests.csv",
            "baselines.csv",
            "curves.csv",
            "fig2a.png",
            "gaps-4/run-00/curve.csv",
            "igaps-4/run-01/stages.csv",
        ] {
            assert!(dir.join("a").join(f).exists(), "{f}");
        }
        // Every learning run went through the detector, and --replot finds the same.
        assert!(a[..3].iter().flatten().all(|o| o.verdict.is_some()));
        for (x, y) in a.iter().zip(&back) {
            for (rx, ry) in x.iter().zip(y) {
                assert_eq!(rx.verdict, ry.verdict);
            }
        }
        let summary = std::fs::read_to_string(dir.join("a/summary.csv")).expect("summary");
        assert!(summary.lines().next().expect("header").contains(",stuck,"));
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn schedules_read_back_by_name_and_tests_pair_with_the_reference() {
        for s in plan::REGIME_SCHEDULES {
            let b = plan::parse_schedule(s).expect("parses");
            assert_eq!(plan::schedule_name(&b), *s);
        }
        assert!(plan::parse_schedule("exp-0-5").is_err());
        assert!(plan::parse_schedule("lin-1").is_err());
        let r = tiny(ExperimentName::Regime, &[6]);
        let pairs = test_pairs(&r);
        assert_eq!(pairs.len(), 3 * plan::REGIME_SCHEDULES.len());
        assert!(pairs.iter().all(|&(a, _)| r.conditions[a].label == "GAPS"));
        assert_eq!(test_pairs(&tiny(ExperimentName::Fig2a, &[6])).len(), 3);
    }
}
