//! `coordinator render`: draws one episode of a saved policy.
//!
//! The episode is simulated with the in-process engine in synchronous rounds (model.md
//! section 4) at the policy file's temperature (or `--beta`), without learning, seeded by
//! `--seed`. The output format follows the extension of `--out`:
//!
//! - `.png`: a strip of `--frames` snapshots at evenly spaced timesteps, side by side on
//!   the same cells (like the seeds' Fig. 1a), so the robot's progress East shows as a
//!   shift from panel to panel; a dashed red line marks the starting centre of mass and a
//!   red tick the current one.
//! - `.gif`: an animation of every round of the episode (`--delay` ms per frame).
//!
//! The drawing of a frame is `world::draw` (shared with the Python environment's
//! `rgb_array`): modules are blue squares, obstacles grey; grid lines are light grey.

use crate::plot::{register_font, FAMILY};
use agent::AnyPolicy;
use anyhow::{bail, Context, Result};
use clap::Args;
use learning::engine::Engine;
use plotters::prelude::*;
use shared::config::{Algorithm, BetaSchedule, RunConfig};
use shared::policy_file::PolicyFile;
use std::path::{Path, PathBuf};
use world::draw::{draw_frame, frame_label, frame_size, render_frame, view};
use world::Lattice;

/// Options of `coordinator render`.
#[derive(Args, Clone, Debug)]
pub struct RenderArgs {
    /// The policy file (policy.bin of a run).
    #[arg(long, value_name = "FILE")]
    pub policy: PathBuf,
    /// Number of modules, as a compact rectangle (default 9, as in the seeds' Fig. 1a).
    #[arg(long, conflicts_with = "lattice")]
    pub modules: Option<u32>,
    /// Initial configuration (and terrain) as a lattice file.
    #[arg(long, value_name = "FILE")]
    pub lattice: Option<PathBuf>,
    /// Rounds of the episode.
    #[arg(long, default_value_t = 50)]
    pub steps: u32,
    /// Seed of the episode's random streams.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Temperature to run the policy at (default: the one saved in the file).
    #[arg(long)]
    pub beta: Option<f64>,
    /// Snapshots in a .png strip.
    #[arg(long, default_value_t = 6)]
    pub frames: usize,
    /// Milliseconds per frame of a .gif.
    #[arg(long, default_value_t = 120)]
    pub delay: u32,
    /// Output file: .png (strip of frames) or .gif (animation).
    #[arg(long, value_name = "FILE")]
    pub out: PathBuf,
}

#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    #[error(transparent)]
    Plot(#[from] crate::plot::PlotError),
    #[error("{path}: cannot draw: {message}")]
    Draw { path: String, message: String },
    #[error("{path}: cannot write: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("{path}: GIF encoding failed: {message}")]
    Gif { path: String, message: String },
    #[error("the picture would be {w} x {h} pixels, too large")]
    TooLarge { w: u32, h: u32 },
}

pub use world::draw::Trajectory;

/// Runs `steps` synchronous rounds of `policy` on `lattice` without learning.
pub fn simulate(
    policy: AnyPolicy,
    lattice: Lattice,
    steps: u32,
    seed: u64,
    beta: f64,
    title: &str,
) -> Trajectory {
    let cfg = RunConfig {
        algorithm: Algorithm::Handcoded, // no updates
        observation: policy.as_dyn().observation(),
        steps,
        seed,
        episodes: 1,
        beta: BetaSchedule::constant(beta),
        ..RunConfig::default()
    };
    let obstacles = lattice.obstacles().to_vec();
    let mut engine = Engine::with_policy(&cfg, lattice, policy);
    let mut frames = vec![engine.lattice().positions().to_vec()];
    for _ in 0..steps {
        engine.step_round_for_debug();
        frames.push(engine.lattice().positions().to_vec());
    }
    Trajectory {
        frames,
        obstacles,
        title: title.to_string(),
    }
}

/// The frames of a strip of `k` snapshots over `len` frames (evenly spaced, first and last
/// included).
pub fn strip_times(len: usize, k: usize) -> Vec<usize> {
    if len == 0 {
        return Vec::new();
    }
    let k = k.clamp(1, len);
    if k == 1 {
        return vec![len - 1];
    }
    (0..k)
        .map(|i| ((i * (len - 1)) as f64 / (k - 1) as f64).round() as usize)
        .collect()
}

/// Writes a PNG strip of `k` snapshots.
pub fn write_strip(tr: &Trajectory, k: usize, path: &Path) -> Result<(), RenderError> {
    register_font()?;
    let (lo, hi) = view(tr);
    let cols = hi.x - lo.x + 1;
    let rows = hi.y - lo.y + 1;
    let times = strip_times(tr.frames.len(), k);
    let k = times.len().max(1) as i32;
    let cs = (1800 / (k * (cols + 1))).clamp(6, 28);
    let top = 26;
    let (pw, ph) = (cols * cs + 12, top + rows * cs + 16);
    let (w, h) = ((pw * k) as u32, (ph + 34) as u32);
    if w > 20_000 || h > 20_000 {
        return Err(RenderError::TooLarge { w, h });
    }
    let de = |m: String| RenderError::Draw {
        path: path.display().to_string(),
        message: m,
    };
    let root = BitMapBackend::new(path, (w, h)).into_drawing_area();
    root.fill(&WHITE).map_err(|x| de(x.to_string()))?;
    let last = tr.frames.len() - 1;
    let caption = format!(
        "{}: {} modules, {} rounds, displacement {:+.2} cells East",
        tr.title,
        tr.frames[0].len(),
        last,
        tr.displacement(last)
    );
    root.draw(&Text::new(
        caption,
        (6, 6),
        (FAMILY, 18).into_font().color(&BLACK),
    ))
    .map_err(|x| de(x.to_string()))?;
    let body = root.margin(34, 0, 0, 0);
    let panels = body.split_evenly((1, k as usize));
    for (panel, &t) in panels.iter().zip(&times) {
        draw_frame(
            panel,
            tr,
            t,
            (lo, hi),
            cs,
            top,
            &format!("t = {t}  ({:+.1})", tr.displacement(t)),
        )
        .map_err(|e| match e {
            world::draw::DrawError::Draw(m) => de(m),
            other => de(other.to_string()),
        })?;
    }
    root.present().map_err(|x| de(x.to_string()))?;
    Ok(())
}

/// Writes a GIF animation of every frame.
pub fn write_gif(tr: &Trajectory, delay_ms: u32, path: &Path) -> Result<(), RenderError> {
    register_font()?;
    let v = view(tr);
    let size = frame_size(v).map_err(|e| match e {
        world::draw::DrawError::TooLarge { w, h } => RenderError::TooLarge { w, h },
        other => RenderError::Draw {
            path: path.display().to_string(),
            message: other.to_string(),
        },
    })?;
    let (w, h) = (size.w, size.h);
    let io = |source| RenderError::Io {
        path: path.display().to_string(),
        source,
    };
    let ge = |e: gif::EncodingError| RenderError::Gif {
        path: path.display().to_string(),
        message: e.to_string(),
    };
    let de = |m: world::draw::DrawError| RenderError::Draw {
        path: path.display().to_string(),
        message: m.to_string(),
    };
    let file = std::fs::File::create(path).map_err(io)?;
    let mut enc =
        gif::Encoder::new(std::io::BufWriter::new(file), w as u16, h as u16, &[]).map_err(ge)?;
    enc.set_repeat(gif::Repeat::Infinite).map_err(ge)?;
    let mut buf = vec![0u8; (w * h * 3) as usize];
    for t in 0..tr.frames.len() {
        let label = frame_label(&tr.title, t, tr.displacement(t));
        render_frame(tr, t, v, size, &label, &mut buf).map_err(de)?;
        let mut frame = gif::Frame::from_rgb_speed(w as u16, h as u16, &buf, 10);
        let hold = if t + 1 == tr.frames.len() { 10 } else { 1 };
        frame.delay = ((delay_ms / 10).max(1) * hold).min(u32::from(u16::MAX)) as u16;
        enc.write_frame(&frame).map_err(ge)?;
    }
    Ok(())
}

/// `coordinator render`.
pub fn run(args: RenderArgs) -> Result<()> {
    let pf = PolicyFile::load(&args.policy)
        .with_context(|| format!("loading policy {}", args.policy.display()))?;
    let path = args.policy.display().to_string();
    let policy = AnyPolicy::from_file(&pf, &path).with_context(|| format!("policy {path}"))?;
    let lattice = match (&args.lattice, args.modules) {
        (Some(p), _) => {
            let text = std::fs::read_to_string(p)
                .with_context(|| format!("reading lattice file {}", p.display()))?;
            world::parse_lattice(&text, &p.display().to_string())?
        }
        (None, Some(0)) => bail!("--modules: must be at least 1"),
        (None, Some(n)) => Lattice::rectangle(n),
        (None, None) => Lattice::rectangle(9),
    };
    if args.steps == 0 || args.steps > 10_000 {
        bail!("--steps: {} is not in 1..=10000", args.steps);
    }
    let beta = args.beta.unwrap_or(pf.beta);
    if !beta.is_finite() || beta < 0.0 {
        bail!("--beta: {beta} is not a finite number >= 0");
    }
    if !lattice.obstacles().is_empty() && pf.observation != shared::ObservationModel::Moore3 {
        tracing::warn!(
            "the policy observes {} and cannot tell obstacles from empty cells",
            pf.observation.name()
        );
    }
    let what = match &pf.representation {
        shared::policy_file::Representation::Table => {
            format!("table policy ({})", pf.observation.name())
        }
        shared::policy_file::Representation::Features { set } => {
            format!("log-linear policy ({set})")
        }
        // The reference gait's files say so in their note (agent::reference_gait).
        shared::policy_file::Representation::Deterministic
            if pf.note.starts_with("reference gait") =>
        {
            "reference gait".to_string()
        }
        shared::policy_file::Representation::Deterministic => "hand-coded policy".to_string(),
    };
    let tr = simulate(policy, lattice, args.steps, args.seed, beta, &what);
    let ext = args
        .out
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    if let Some(parent) = args.out.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent)
            .with_context(|| format!("creating {}", parent.display()))?;
    }
    match ext.as_deref() {
        Some("png") => write_strip(&tr, args.frames, &args.out)?,
        Some("gif") => write_gif(&tr, args.delay, &args.out)?,
        _ => bail!(
            "--out {}: the extension must be .png or .gif",
            args.out.display()
        ),
    }
    println!(
        "rendered {} rounds of {} modules: displacement {:+.2} cells East -> {}",
        args.steps,
        tr.frames[0].len(),
        tr.displacement(tr.frames.len() - 1),
        args.out.display()
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn strip_times_are_even_and_include_both_ends() {
        assert_eq!(strip_times(51, 6), vec![0, 10, 20, 30, 40, 50]);
        assert_eq!(strip_times(3, 6), vec![0, 1, 2]);
        assert_eq!(strip_times(5, 1), vec![4]);
        assert!(strip_times(0, 3).is_empty());
    }

    #[test]
    fn the_hand_coded_policy_renders_to_png_and_gif() {
        let p = AnyPolicy::Fixed(agent::handcoded::policy(shared::ObservationModel::Moore2));
        let tr = simulate(p, Lattice::rectangle(6), 12, 3, 1.0, "hand-coded");
        assert_eq!(tr.frames.len(), 13);
        assert!(tr.displacement(12) > 0.0);
        let dir =
            std::env::temp_dir().join(format!("coordinator-render-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("tmp");
        write_strip(&tr, 4, &dir.join("s.png")).expect("png");
        write_gif(&tr, 100, &dir.join("a.gif")).expect("gif");
        let gif = std::fs::read(dir.join("a.gif")).expect("gif file");
        assert_eq!(&gif[..6], b"GIF89a");
        let mut dec = gif::DecodeOptions::new()
            .read_info(gif.as_slice())
            .expect("decodes");
        let mut frames = 0;
        while dec.read_next_frame().expect("frame decodes").is_some() {
            frames += 1;
        }
        assert_eq!(frames, 13);
        assert!(
            std::fs::metadata(dir.join("s.png"))
                .expect("png file")
                .len()
                > 1000
        );
        std::fs::remove_dir_all(&dir).ok();
    }
}
