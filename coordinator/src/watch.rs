//! `coordinator watch DIR`: a running swarm's robot drawn in the terminal, live.
//!
//! The world-server broadcasts the lattice after every synchronous round (every n
//! requests in asynchronous runs) on the run's state service; this viewer subscribes to it
//! like any observer (lossy by design: it draws the newest state at most `--fps` times a
//! second and never slows the swarm down), and stops when the run's coordinator is gone.

use anyhow::{bail, Context, Result};
use shared::config::RunConfig;
use shared::transport::StateObserver;
use std::io::Write;
use std::path::PathBuf;
use std::time::{Duration, Instant};
use transport_ipc::{self as ipc, IpcOptions, StateWatcher};
use world::server::StateFrame;

pub use learning::output::RUN_ID_FILE;

#[derive(clap::Args, Debug, Clone)]
pub struct WatchArgs {
    /// The running swarm's output directory (`coordinator swarm --out DIR`, or
    /// `runs/swarm` for `scripts/launch-swarm.sh`).
    pub dir: PathBuf,
    /// Stop after drawing this many frames (0: until the run ends or Ctrl-C).
    #[arg(long, default_value_t = 0)]
    pub frames: u64,
    /// Frames drawn per second, at most.
    #[arg(long, default_value_t = 8.0)]
    pub fps: f64,
    /// Print each frame below the previous one instead of redrawing in place.
    #[arg(long)]
    pub plain: bool,
    /// How long to wait for the swarm to come up (seconds), e.g. when started right
    /// after it.
    #[arg(long, default_value_t = 10.0)]
    pub wait: f64,
}

/// A frame as text: a header line, then the lattice rows from the top (`#` module, `X`
/// obstacle, `.` empty), with the column of x = 0 marked below.
pub fn draw(f: &StateFrame) -> String {
    let all = f.modules.iter().chain(f.obstacles.iter());
    let (mut x0, mut x1, mut y0, mut y1) = (i32::MAX, i32::MIN, i32::MAX, i32::MIN);
    for &(x, y) in all {
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    let n = f.modules.len().max(1) as f64;
    let mean_x = f.modules.iter().map(|m| f64::from(m.0)).sum::<f64>() / n;
    let out_reward = mean_x - f.start_sum_x as f64 / n;
    let mut out = format!(
        "episode {}  round {}  {} modules  centre of mass x = {:.2}  reward so far {:+.2}\n",
        f.episode,
        f.step + 1,
        f.modules.len(),
        mean_x,
        out_reward
    );
    if x0 > x1 {
        return out;
    }
    let (x0, x1) = (x0.min(0) - 1, x1 + 1);
    let w = (x1 - x0 + 1) as usize;
    let mut grid = vec![vec!['.'; w]; (y1 - y0 + 1) as usize];
    for &(x, y) in &f.obstacles {
        grid[(y1 - y) as usize][(x - x0) as usize] = 'X';
    }
    for &(x, y) in &f.modules {
        grid[(y1 - y) as usize][(x - x0) as usize] = '#';
    }
    for row in grid {
        out.extend(row);
        out.push('\n');
    }
    let mut axis = vec![' '; w];
    axis[(-x0) as usize] = '^';
    out.extend(axis);
    out.push_str(" x = 0\n");
    out
}

/// Whether the run's coordinator is alive.
fn coordinator_alive(layout: &shared::transport::SwarmLayout) -> Result<bool> {
    Ok(ipc::list_nodes(layout)?
        .iter()
        .any(|n| n.name == "coordinator" && n.state == ipc::NodeLiveness::Alive))
}

pub fn run(args: WatchArgs) -> Result<()> {
    let toml = args.dir.join("run.toml");
    let cfg = RunConfig::load(&toml).with_context(|| format!("loading {}", toml.display()))?;
    let id_path = args.dir.join(RUN_ID_FILE);
    let run_id = std::fs::read_to_string(&id_path)
        .with_context(|| {
            format!(
                "reading {}: is {} the directory of a swarm run (coordinator swarm --out DIR)?",
                id_path.display(),
                args.dir.display()
            )
        })?
        .trim()
        .to_string();
    let modules = world::format::initial_lattice(&cfg.robot)?.module_count() as u32;
    let layout = shared::messages::layout_for(&run_id, modules, &cfg);
    let deadline = Instant::now() + Duration::from_secs_f64(args.wait.max(0.0));
    while !coordinator_alive(&layout)? {
        if Instant::now() >= deadline {
            bail!(
                "no swarm is running in {} (run id {run_id}): start one with coordinator swarm --out {}",
                args.dir.display(),
                args.dir.display()
            );
        }
        std::thread::sleep(Duration::from_millis(200));
    }
    let mut w: StateWatcher = StateWatcher::open(
        &layout,
        &format!("view-{}", std::process::id()),
        &IpcOptions::default(),
    )
    .context("opening the run's state broadcast")?;
    let result = view(&mut w, &layout, &args);
    // The watcher's node is gone: if the run's processes are too, its files go.
    drop(w);
    transport_ipc::sweep::leave(&run_id);
    result
}

/// Draws the run's states until it ends, or `args.frames` are drawn.
fn view(
    w: &mut StateWatcher,
    layout: &shared::transport::SwarmLayout,
    args: &WatchArgs,
) -> Result<()> {
    let period = Duration::from_secs_f64(1.0 / args.fps.max(0.1));
    let mut drawn = 0u64;
    let mut last_draw: Option<Instant> = None;
    let mut last_frame = Instant::now();
    let stdout = std::io::stdout();
    loop {
        let Some(bytes) = w.next(Duration::from_millis(250))? else {
            if last_frame.elapsed() > Duration::from_secs(2) {
                last_frame = Instant::now();
                if !coordinator_alive(layout)? {
                    println!("the run is over ({drawn} frames drawn)");
                    return Ok(());
                }
            }
            continue;
        };
        last_frame = Instant::now();
        if last_draw.is_some_and(|t| t.elapsed() < period) {
            continue;
        }
        let bytes = w.latest()?.unwrap_or(bytes);
        let frame: StateFrame =
            match bincode::serde::decode_from_slice(&bytes, bincode::config::standard()) {
                Ok((f, _)) => f,
                Err(e) => {
                    tracing::warn!(error = %e, "a state that does not decode; skipped");
                    continue;
                }
            };
        let text = draw(&frame);
        let mut out = stdout.lock();
        if args.plain {
            writeln!(out, "{text}")?;
        } else {
            // Home and clear, then the frame.
            write!(out, "\x1b[H\x1b[2J{text}")?;
        }
        out.flush()?;
        drawn += 1;
        last_draw = Some(Instant::now());
        if args.frames > 0 && drawn >= args.frames {
            return Ok(());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_frame_draws_modules_obstacles_and_the_origin() {
        let f = StateFrame {
            episode: 3,
            step: 7,
            modules: vec![(0, 0), (1, 0), (1, 1)],
            obstacles: vec![(2, 0)],
            start_sum_x: 0,
        };
        let text = draw(&f);
        let lines: Vec<&str> = text.lines().collect();
        assert!(
            lines[0].starts_with("episode 3  round 8  3 modules"),
            "{text}"
        );
        assert!(lines[0].contains("reward so far +0.67"), "{text}");
        // x from -1 to 3, y from 1 down to 0.
        assert_eq!(lines[1], "..#..");
        assert_eq!(lines[2], ".##X.");
        assert_eq!(lines[3], " ^    x = 0");
    }
}
