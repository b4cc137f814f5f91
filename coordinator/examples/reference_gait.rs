//! The reference gait at scale (issue 24), measured on the world's episode core directly:
//! synchronous rounds, T = 50, the compact rectangle of `--modules N`, no learning.
//!
//! ```text
//! cargo run --release -p coordinator --example reference_gait -- measure \
//!     --sizes 6,20,70,200 --seeds 100 --episodes 10 --out docs/results/reference-gait
//! cargo run --release -p coordinator --example reference_gait -- search \
//!     --modules 70 --seeds 8 --episodes 2 --sweeps 4 --start hand-coded
//! cargo run --release -p coordinator --example reference_gait -- save --modules 70 --out FILE.bin
//! cargo run --release -p coordinator --example reference_gait -- greedy --policy policy.bin
//! ```
//!
//! `measure` plays every candidate (the hand-coded policy, the two-lane tread, the
//! searched tables of `agent::reference_gait`, and `--table FILE`s) at every size:
//! seed s = 1..=S gives the world's stream `stream(s, World)` (the turn order), each seed
//! plays E episodes in a row on it, as a run of `coordinator train` does; it writes
//! `episodes.csv` (every episode's reward) and `summary.csv` (per policy and size: the
//! mean over seeds with a 95 % t interval over the S seed means). `search` is the
//! coordinate ascent that looks for a better deterministic table than a start policy
//! (every observation's action in turn, keeping a change when the mean reward over the
//! search seeds, which are `1_000_000 + s` and never measured, rises); it prints the table
//! found (entries the local rules never allow written as `NOP`). `save` writes the
//! reference gait of `--modules N` as a policy file for `coordinator render`. `greedy`
//! prints the deterministic table of a learned policy file (a Moore-2 table or LLGAPS
//! policy): each observation's most probable action (the lowest index among equals), the
//! entries the local rules never allow written as `NOP`, for `measure --table`.

use anyhow::{bail, Context, Result};
use learning::table::{self, Fixed};
use shared::{Action, ActionSet, ObservationModel};
use std::path::PathBuf;
use world::episode::{EpisodeCore, Rules};
use world::Lattice;

const STEPS: u32 = 50;

fn rules() -> Rules {
    Rules {
        observation: ObservationModel::Moore2,
        actions: ActionSet::Standard,
        steps: STEPS,
    }
}

/// `episodes` episodes of the deterministic table `choice` on `n` modules with the
/// world's stream of `seed`: each episode's reward. The observations seen are marked in
/// `seen`.
fn play(choice: &[u8], n: u32, seed: u64, episodes: u32, seen: &mut [bool]) -> Vec<f64> {
    let mut core = EpisodeCore::new(rules(), Lattice::rectangle(n), seed);
    (0..episodes)
        .map(|_| {
            core.begin();
            for _ in 0..STEPS {
                core.play_round(|c, id| {
                    let o = c.observe(id) as usize;
                    seen[o] = true;
                    c.apply(id, usize::from(choice[o]));
                });
            }
            debug_assert!(core.is_whole());
            core.reward()
        })
        .collect()
}

/// A table written by `search`: 256 action indices, comma separated (one CSV record).
fn read_table(path: &std::path::Path) -> Result<Vec<u8>> {
    let mut r = csv::ReaderBuilder::new()
        .has_headers(false)
        .trim(csv::Trim::All)
        .from_path(path)
        .with_context(|| format!("read {}", path.display()))?;
    let rec = match r.records().next() {
        Some(rec) => rec.with_context(|| format!("read {}", path.display()))?,
        None => csv::StringRecord::new(),
    };
    let t: Vec<u8> = rec
        .iter()
        .enumerate()
        .map(|(i, f)| {
            f.parse::<u8>()
                .ok()
                .filter(|&a| usize::from(a) < Action::COUNT)
                .with_context(|| {
                    format!(
                        "{}: field {}: {f:?} is not an action index",
                        path.display(),
                        i + 1
                    )
                })
        })
        .collect::<Result<_>>()?;
    if t.len() != 256 {
        bail!("{}: {} fields, want 256", path.display(), t.len());
    }
    Ok(t)
}

/// Every candidate: the hand-coded policy, the two-lane tread, the searched tables of
/// `agent::reference_gait`, and the tables of `--table` files.
fn policies(tables: &[PathBuf]) -> Result<Vec<(String, Vec<u8>)>> {
    let mut v = Vec::new();
    for name in ["hand-coded", "two-lane"]
        .into_iter()
        .chain(agent::reference_gait::SEARCHED.iter().map(|s| s.name))
    {
        let t = agent::reference_gait::by_name(name).context("a known candidate")?;
        v.push((name.to_string(), t));
    }
    for t in tables {
        let name = t
            .file_stem()
            .map_or("table".into(), |s| s.to_string_lossy().into_owned());
        v.push((name, read_table(t)?));
    }
    Ok(v)
}

/// `NOP` in place of every entry that the lattice's local rules can never allow (the
/// same behaviour: such a move always fails).
fn canonical(t: &mut [u8]) {
    for (o, a) in t.iter_mut().enumerate() {
        let cells = shared::observation::decode(ObservationModel::Moore2, o as u32);
        if !agent::reference_gait::locally_possible(&cells, Action::ALL[usize::from(*a)]) {
            *a = Action::Nop.index() as u8;
        }
    }
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

/// Mean and the half-width of its 95 % t interval.
fn mean_ci(v: &[f64]) -> (f64, f64) {
    use statrs::distribution::{ContinuousCDF, StudentsT};
    let m = mean(v);
    if v.len() < 2 {
        return (m, f64::NAN);
    }
    let var = v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (v.len() - 1) as f64;
    let q =
        StudentsT::new(0.0, 1.0, (v.len() - 1) as f64).map_or(f64::NAN, |t| t.inverse_cdf(0.975));
    (m, q * (var / v.len() as f64).sqrt())
}

struct Opts {
    sizes: Vec<u32>,
    seeds: u64,
    episodes: u32,
    out: Option<PathBuf>,
    modules: u32,
    sweeps: u32,
    start: String,
    /// Tables found by `search` (files of 256 comma-separated action indices), measured
    /// beside the designed policies, or the start of a search.
    tables: Vec<PathBuf>,
    /// A learned policy file (`greedy`).
    policy: Option<PathBuf>,
}

fn parse(args: &[String]) -> Result<Opts> {
    let mut o = Opts {
        sizes: vec![6, 20, 70, 200],
        seeds: 100,
        episodes: 10,
        out: None,
        modules: 70,
        sweeps: 2,
        start: "hand-coded".into(),
        tables: Vec::new(),
        policy: None,
    };
    let mut it = args.iter();
    while let Some(a) = it.next() {
        let mut val = || {
            it.next()
                .with_context(|| format!("{a} needs a value"))
                .map(String::as_str)
        };
        match a.as_str() {
            "--sizes" => {
                o.sizes = val()?
                    .split(',')
                    .map(|s| s.parse().with_context(|| format!("--sizes: {s:?}")))
                    .collect::<Result<_>>()?
            }
            "--seeds" => o.seeds = val()?.parse().context("--seeds")?,
            "--episodes" => o.episodes = val()?.parse().context("--episodes")?,
            "--out" => o.out = Some(PathBuf::from(val()?)),
            "--modules" => o.modules = val()?.parse().context("--modules")?,
            "--sweeps" => o.sweeps = val()?.parse().context("--sweeps")?,
            "--start" => o.start = val()?.to_string(),
            "--table" => o.tables.push(PathBuf::from(val()?)),
            "--policy" => o.policy = Some(PathBuf::from(val()?)),
            other => bail!("unknown option {other:?}"),
        }
    }
    Ok(o)
}

fn write(path: &std::path::Path, text: &str) -> Result<()> {
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, text).with_context(|| format!("write {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("rename to {}", path.display()))
}

/// A row of `episodes.csv`: one episode of a policy.
#[derive(Default, serde::Serialize)]
struct EpisodeRow<'a> {
    policy: &'a str,
    modules: u32,
    seed: u64,
    episode: usize,
    reward: Fixed<4>,
}

/// A row of `summary.csv`: a policy at a size, over every seed.
#[derive(Default, serde::Serialize)]
struct SummaryRow {
    policy: String,
    modules: u32,
    seeds: u64,
    episodes_per_seed: u32,
    mean: Fixed<4>,
    ci95_lo: Fixed<4>,
    ci95_hi: Fixed<4>,
    min_seed_mean: Fixed<4>,
    max_seed_mean: Fixed<4>,
}

fn measure(o: &Opts) -> Result<()> {
    let mut eps = table::writer::<EpisodeRow>()?;
    let mut sum = Vec::new();
    let mut by: Vec<(String, u32, f64)> = Vec::new();
    for &n in &o.sizes {
        for (name, choice) in policies(&o.tables)? {
            let mut seed_means = Vec::new();
            for s in 1..=o.seeds {
                let r = play(&choice, n, s, o.episodes, &mut [false; 256]);
                for (e, x) in r.iter().enumerate() {
                    eps.serialize(EpisodeRow {
                        policy: &name,
                        modules: n,
                        seed: s,
                        episode: e,
                        reward: Fixed(*x),
                    })?;
                }
                seed_means.push(mean(&r));
            }
            let (m, h) = mean_ci(&seed_means);
            let lo = seed_means.iter().copied().fold(f64::INFINITY, f64::min);
            let hi = seed_means.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            sum.push(SummaryRow {
                policy: name.to_string(),
                modules: n,
                seeds: o.seeds,
                episodes_per_seed: o.episodes,
                mean: Fixed(m),
                ci95_lo: Fixed(m - h),
                ci95_hi: Fixed(m + h),
                min_seed_mean: Fixed(lo),
                max_seed_mean: Fixed(hi),
            });
            by.push((name.to_string(), n, m));
        }
    }
    let sum = String::from_utf8(table::to_bytes(sum)?)?;
    let eps = String::from_utf8(table::finish(eps)?)?;
    print!("{sum}");
    if let Some(dir) = &o.out {
        std::fs::create_dir_all(dir).with_context(|| format!("create {}", dir.display()))?;
        write(&dir.join("summary.csv"), &sum)?;
        write(&dir.join("episodes.csv"), &eps)?;
    }
    Ok(())
}

fn search(o: &Opts) -> Result<()> {
    let mut table = match o.start.as_str() {
        "table" => read_table(
            o.tables
                .first()
                .context("--start table needs --table FILE")?,
        )?,
        name => agent::reference_gait::by_name(name).with_context(|| {
            format!("--start: {name:?} (hand-coded, two-lane, a searched table, or table)")
        })?,
    };
    let score = |t: &[u8], seen: &mut [bool]| -> f64 {
        let r: Vec<f64> = (1..=o.seeds)
            .flat_map(|s| play(t, o.modules, 1_000_000 + s, o.episodes, seen))
            .collect();
        mean(&r)
    };
    let mut seen = [false; 256];
    let mut best = score(&table, &mut seen);
    eprintln!("start {}: {best:.4}", o.start);
    for sweep in 0..o.sweeps {
        let mut changed = 0;
        for obs in 0..256 {
            // An observation no module met cannot change an episode: skip it.
            if !seen[obs] {
                continue;
            }
            let mut best_a = table[obs];
            for a in 0..Action::COUNT as u8 {
                if a == best_a {
                    continue;
                }
                table[obs] = a;
                let mut seen_now = [false; 256];
                let s = score(&table, &mut seen_now);
                if s > best + 1e-9 {
                    best = s;
                    best_a = a;
                    seen = seen_now;
                    changed += 1;
                    eprintln!("sweep {sweep}: observation {obs} -> {a}: {best:.4}");
                }
            }
            table[obs] = best_a;
        }
        eprintln!("sweep {sweep}: {changed} changes, {best:.4}");
        if changed == 0 {
            break;
        }
    }
    canonical(&mut table);
    let text: Vec<String> = table.iter().map(u8::to_string).collect();
    println!("{}", text.join(","));
    Ok(())
}

fn save(o: &Opts) -> Result<()> {
    let Some(path) = &o.out else {
        bail!("save needs --out FILE")
    };
    let p = agent::AnyPolicy::Fixed(agent::reference_gait::policy(o.modules));
    p.to_file(
        1.0,
        &format!(
            "reference gait for {} modules (agent::reference_gait)",
            o.modules
        ),
    )
    .save(path)
    .with_context(|| format!("save {}", path.display()))
}

fn greedy(o: &Opts) -> Result<()> {
    let path = o.policy.as_ref().context("greedy needs --policy FILE")?;
    let name = path.display().to_string();
    let f = shared::policy_file::PolicyFile::load(path).with_context(|| format!("load {name}"))?;
    f.expect_shape(ObservationModel::Moore2, Action::COUNT as u16, &name)?;
    let p = agent::AnyPolicy::from_file(&f, &name)?;
    let mut prefs = vec![0.0; Action::COUNT];
    let mut table: Vec<u8> = (0..256u32)
        .map(|obs| {
            p.as_dyn().preferences(obs, &mut prefs);
            let mut best = 0;
            for (a, &v) in prefs.iter().enumerate() {
                if v > prefs[best] {
                    best = a;
                }
            }
            best as u8
        })
        .collect();
    canonical(&mut table);
    let text: Vec<String> = table.iter().map(u8::to_string).collect();
    println!("{}", text.join(","));
    Ok(())
}

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let Some(cmd) = args.first() else {
        bail!("usage: reference_gait measure|search|save [options]")
    };
    let o = parse(&args[1..])?;
    match cmd.as_str() {
        "measure" => measure(&o),
        "search" => search(&o),
        "save" => save(&o),
        "greedy" => greedy(&o),
        other => bail!("unknown command {other:?}"),
    }
}
