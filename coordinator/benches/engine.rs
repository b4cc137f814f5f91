//! Engine throughput against its floor (issue 7).
//!
//! ```text
//! cargo bench -p coordinator --bench engine              # summary table, then divan
//! BENCH_SUMMARY_ONLY=1 cargo bench -p coordinator --bench engine
//! ```
//!
//! The summary measures, for 6, 20, 70, 1,000 and 10,000 modules (synchronous pooled GAPS,
//! table policy, Moore-2, T = 50, learning at every episode's end, exactly what
//! `coordinator train` runs), the engine's module-steps per second, and in the same run a
//! *floor loop* doing only what a module-step cannot avoid: one random draw from the
//! module's own stream and one lookup in a policy table of cumulative probabilities. It
//! prints the floor/engine ratio, the cost of one round and the growth of the per-step cost
//! with N. Then divan measures the same episodes with its statistics.

use std::hint::black_box;
use std::time::{Duration, Instant};

use learning::engine::Engine;
use shared::config::RunConfig;
use shared::rng::{self, Pcg64Mcg, Stream};

const SIZES: [u32; 5] = [6, 20, 70, 1_000, 10_000];
const STEPS: u32 = 50;

fn config(n: u32) -> RunConfig {
    let mut c = RunConfig::default();
    c.robot.modules = Some(n);
    c.episodes = 1_000_000; // only the beta schedule's length (constant beta anyway)
    c.steps = STEPS;
    c.seed = 1;
    c
}

/// The floor: per module-step one 53-bit draw from the module's own stream and one lookup
/// in a cumulative-probability table (256 observations x 9 actions), the observation of
/// the next step depending on the action drawn (so nothing can be hoisted).
struct Floor {
    rngs: Vec<Pcg64Mcg>,
    obs: Vec<u32>,
    cdf: Vec<f64>,
}

impl Floor {
    fn new(n: u32) -> Floor {
        let mut r = rng::stream(7, Stream::Aux(7));
        let mut cdf = vec![0.0; 256 * 9];
        for row in cdf.chunks_mut(9) {
            let mut acc = 0.0;
            for c in row.iter_mut() {
                acc += 0.1 + rng::unit(&mut r);
                *c = acc;
            }
            let total = acc;
            row.iter_mut().for_each(|c| *c /= total);
        }
        Floor {
            rngs: (0..n).map(|i| rng::stream(1, Stream::Module(i))).collect(),
            obs: (0..n).map(|i| i % 256).collect(),
            cdf,
        }
    }

    /// One "episode": T rounds over every module. Returns a checksum.
    #[inline(never)]
    fn episode(&mut self) -> u64 {
        let mut sum = 0u64;
        for _ in 0..STEPS {
            for (r, o) in self.rngs.iter_mut().zip(self.obs.iter_mut()) {
                let u = rng::unit(r);
                let row = &self.cdf[*o as usize * 9..*o as usize * 9 + 9];
                let a = row.iter().position(|&c| u < c).unwrap_or(8) as u32;
                *o = (*o * 37 + a + 1) & 255;
                sum += u64::from(a);
            }
        }
        sum
    }
}

/// Nanoseconds this thread has run on a CPU (/proc/thread-self/schedstat): the rates are
/// per CPU-second, so that time slices lost to other processes on a shared machine do not
/// count (falls back to wall-clock time where schedstat is missing).
fn thread_cpu_ns() -> Option<u64> {
    std::fs::read_to_string("/proc/thread-self/schedstat")
        .ok()?
        .split_whitespace()
        .next()?
        .parse()
        .ok()
}

/// Runs `episode` for about `budget` (at least `min_eps` episodes) after a warm-up and
/// returns module-steps per second.
fn rate(n: u32, budget: Duration, min_eps: u32, mut episode: impl FnMut()) -> f64 {
    // Warm up: caches, the sampler's rows, the branch predictors.
    let warm = Instant::now();
    let mut w = 0;
    while w < 2 || (warm.elapsed() < budget / 5 && w < 1_000) {
        episode();
        w += 1;
    }
    let start = Instant::now();
    let cpu0 = thread_cpu_ns();
    let mut eps = 0u64;
    while eps < u64::from(min_eps) || start.elapsed() < budget {
        episode();
        eps += 1;
    }
    let wall = start.elapsed().as_secs_f64();
    let secs = match (cpu0, thread_cpu_ns()) {
        (Some(a), Some(b)) if b > a => (b - a) as f64 / 1e9,
        _ => wall,
    };
    (eps * u64::from(n) * u64::from(STEPS)) as f64 / secs
}

/// Best of `reps` measurements (the least disturbed by the other core's load).
fn best(reps: u32, mut f: impl FnMut() -> f64) -> f64 {
    (0..reps).map(|_| f()).fold(0.0, f64::max)
}

fn summary() {
    let budget = Duration::from_millis(
        std::env::var("BENCH_MS")
            .ok()
            .and_then(|s| s.parse().ok())
            .unwrap_or(600),
    );
    println!("engine: synchronous pooled GAPS, table policy, Moore-2, T = {STEPS}, best of 3 runs of ~{budget:?}, per CPU-second of the bench thread");
    println!(
        "{:>7} {:>14} {:>14} {:>12} {:>12} {:>13} {:>12} {:>10}",
        "modules",
        "engine Mstep/s",
        "floor Mstep/s",
        "floor/engine",
        "ns/mod-step",
        "us/round",
        "episodes/s",
        "vs 6 (x)"
    );
    // BENCH_SIZES=70,1000 measures only these (for profiling); BENCH_NO_FLOOR skips the floor.
    let sizes: Vec<u32> = std::env::var("BENCH_SIZES")
        .ok()
        .map(|s| s.split(',').filter_map(|x| x.trim().parse().ok()).collect())
        .unwrap_or_else(|| SIZES.to_vec());
    let no_floor = std::env::var_os("BENCH_NO_FLOOR").is_some();
    let mut base = None;
    for n in sizes {
        let mut engine = Engine::new(&config(n)).expect("engine");
        let e = best(3, || {
            rate(n, budget, 2, || {
                black_box(engine.run_episode());
            })
        });
        let mut floor = Floor::new(n);
        let f = if no_floor {
            f64::NAN
        } else {
            best(3, || {
                rate(n, budget, 2, || {
                    black_box(floor.episode());
                })
            })
        };
        let ns = 1e9 / e;
        let b = *base.get_or_insert(ns);
        println!(
            "{:>7} {:>14.2} {:>14.2} {:>12.2} {:>12.1} {:>13.2} {:>12.1} {:>10.2}",
            n,
            e / 1e6,
            f / 1e6,
            f / e,
            ns,
            ns * f64::from(n) / 1e3,
            e / (f64::from(n) * f64::from(STEPS)),
            ns / b
        );
    }
}

fn main() {
    summary();
    if std::env::var_os("BENCH_SUMMARY_ONLY").is_none() {
        divan::main();
    }
}

/// One engine episode (T = 50 rounds and the GAPS update) of `n` modules; items are
/// module-steps.
#[divan::bench(args = SIZES, sample_count = 20, sample_size = 1)]
fn engine_episode(bencher: divan::Bencher, n: u32) {
    let mut engine = Engine::new(&config(n)).expect("engine");
    for _ in 0..3 {
        engine.run_episode();
    }
    bencher
        .counter(divan::counter::ItemsCount::new(n as usize * STEPS as usize))
        .bench_local(|| black_box(engine.run_episode()));
}

/// The floor loop for `n` modules over T = 50 rounds; items are module-steps.
#[divan::bench(args = SIZES, sample_count = 20, sample_size = 1)]
fn floor_episode(bencher: divan::Bencher, n: u32) {
    let mut floor = Floor::new(n);
    bencher
        .counter(divan::counter::ItemsCount::new(n as usize * STEPS as usize))
        .bench_local(|| black_box(floor.episode()));
}
