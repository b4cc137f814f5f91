//! The robot's picture (feature `draw`): one frame of an episode drawn with plotters, the
//! same drawing for `coordinator render` (its .png strips and .gif animations) and the
//! Python environment's `rgb_array` (python/).
//!
//! Modules are blue squares, obstacles grey; grid lines are light grey; a dashed red line
//! marks the starting centre of mass and a red tick the current one. Text uses the bundled
//! font (DejaVu Sans, `world/assets/`, Bitstream Vera license), so that a machine with no
//! system fonts draws readable labels.

use crate::Pos;
use plotters::prelude::*;

/// The bundled font.
pub static FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");

/// The family name the bundled font is registered under.
pub const FAMILY: &str = "sans-serif";

#[derive(Debug, thiserror::Error)]
pub enum DrawError {
    #[error("the bundled font does not load")]
    Font,
    #[error("cannot draw: {0}")]
    Draw(String),
    #[error("the picture would be {w} x {h} pixels, too large")]
    TooLarge { w: u32, h: u32 },
}

/// Registers the bundled font (once per process).
pub fn register_font() -> Result<(), DrawError> {
    static DONE: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    let ok = *DONE
        .get_or_init(|| plotters::style::register_font(FAMILY, FontStyle::Normal, FONT).is_ok());
    if ok {
        Ok(())
    } else {
        Err(DrawError::Font)
    }
}

/// An episode to draw: module positions after each round (index 0: the start).
#[derive(Clone, Debug)]
pub struct Trajectory {
    pub frames: Vec<Vec<Pos>>,
    pub obstacles: Vec<Pos>,
    /// The caption's subject, e.g. "llgaps moore2-144".
    pub title: String,
}

impl Trajectory {
    /// Reward so far at frame `t`: centre-of-mass displacement along x.
    pub fn displacement(&self, t: usize) -> f64 {
        center_x(&self.frames[t]) - center_x(&self.frames[0])
    }
}

fn center_x(p: &[Pos]) -> f64 {
    if p.is_empty() {
        0.0
    } else {
        p.iter().map(|q| f64::from(q.x)).sum::<f64>() / p.len() as f64
    }
}

/// The cells shown: every module position of the episode with a margin of one cell, and
/// the obstacles under that stretch.
pub fn view(t: &Trajectory) -> (Pos, Pos) {
    let mut lo = Pos::new(i32::MAX, i32::MAX);
    let mut hi = Pos::new(i32::MIN, i32::MIN);
    for p in t.frames.iter().flatten() {
        lo = Pos::new(lo.x.min(p.x), lo.y.min(p.y));
        hi = Pos::new(hi.x.max(p.x), hi.y.max(p.y));
    }
    lo = Pos::new(lo.x - 1, lo.y - 1);
    hi = Pos::new(hi.x + 1, hi.y + 1);
    for o in &t.obstacles {
        if o.x >= lo.x && o.x <= hi.x {
            lo.y = lo.y.min(o.y);
            hi.y = hi.y.max(o.y);
        }
    }
    (lo, hi)
}

const MODULE: RGBColor = RGBColor(0, 114, 178);
const MODULE_EDGE: RGBColor = RGBColor(0, 60, 100);
const OBSTACLE: RGBColor = RGBColor(120, 120, 120);
const GRID: RGBColor = RGBColor(225, 225, 225);
const MARK: RGBColor = RGBColor(213, 50, 0);

/// Draws frame `t` of the trajectory into `area` (whose pixel size fits the view at `cs`
/// pixels per cell below a caption band of `top` pixels).
pub fn draw_frame<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    tr: &Trajectory,
    t: usize,
    (lo, hi): (Pos, Pos),
    cs: i32,
    top: i32,
    label: &str,
) -> Result<(), DrawError> {
    let e = |x: DrawingAreaErrorKind<DB::ErrorType>| DrawError::Draw(x.to_string());
    let cols = hi.x - lo.x + 1;
    let rows = hi.y - lo.y + 1;
    let px = |p: Pos| ((p.x - lo.x) * cs + 4, top + (hi.y - p.y) * cs);
    area.draw(&Text::new(
        label.to_string(),
        (4, 4),
        (FAMILY, 16).into_font().color(&BLACK),
    ))
    .map_err(e)?;
    for c in 0..=cols {
        area.draw(&PathElement::new(
            vec![(c * cs + 4, top), (c * cs + 4, top + rows * cs)],
            GRID,
        ))
        .map_err(e)?;
    }
    for r in 0..=rows {
        area.draw(&PathElement::new(
            vec![(4, top + r * cs), (cols * cs + 4, top + r * cs)],
            GRID,
        ))
        .map_err(e)?;
    }
    for o in tr
        .obstacles
        .iter()
        .filter(|o| o.x >= lo.x && o.x <= hi.x && o.y >= lo.y && o.y <= hi.y)
    {
        let (x, y) = px(*o);
        area.draw(&Rectangle::new(
            [(x, y), (x + cs, y + cs)],
            OBSTACLE.filled(),
        ))
        .map_err(e)?;
    }
    for p in &tr.frames[t] {
        let (x, y) = px(*p);
        area.draw(&Rectangle::new(
            [(x + 1, y + 1), (x + cs - 1, y + cs - 1)],
            MODULE.filled(),
        ))
        .map_err(e)?;
        area.draw(&Rectangle::new(
            [(x + 1, y + 1), (x + cs - 1, y + cs - 1)],
            MODULE_EDGE.stroke_width(1),
        ))
        .map_err(e)?;
    }
    // Centre of mass: start (dashed line) and now (tick below the grid).
    let cx = |c: f64| ((c - f64::from(lo.x) + 0.5) * f64::from(cs)) as i32 + 4;
    let x0 = cx(center_x(&tr.frames[0]));
    let mut y = top;
    while y < top + rows * cs {
        area.draw(&PathElement::new(
            vec![(x0, y), (x0, (y + 5).min(top + rows * cs))],
            MARK.stroke_width(1),
        ))
        .map_err(e)?;
        y += 9;
    }
    let xn = cx(center_x(&tr.frames[t]));
    let yb = top + rows * cs;
    area.draw(&Polygon::new(
        vec![(xn, yb + 2), (xn - 6, yb + 12), (xn + 6, yb + 12)],
        MARK.filled(),
    ))
    .map_err(e)?;
    Ok(())
}

/// The pixel layout of one animation frame (a .gif's, the Python `rgb_array`'s): `cs`
/// pixels per cell below a caption band of `top` pixels, `w` x `h` pixels in all.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FrameSize {
    pub cs: i32,
    pub top: i32,
    pub w: u32,
    pub h: u32,
}

/// Largest side of an animation frame, in pixels.
pub const MAX_FRAME_SIDE: u32 = 4000;

/// The layout of an animation frame of `view`: about 640 pixels wide, 4 to 24 pixels per
/// cell; refused beyond [`MAX_FRAME_SIDE`].
pub fn frame_size((lo, hi): (Pos, Pos)) -> Result<FrameSize, DrawError> {
    let cols = hi.x - lo.x + 1;
    let rows = hi.y - lo.y + 1;
    let cs = (640 / (cols + 1)).clamp(4, 24);
    let top = 26;
    let (w, h) = (
        (i64::from(cols) * i64::from(cs) + 12) as u32,
        (i64::from(top) + i64::from(rows) * i64::from(cs) + 16) as u32,
    );
    if w > MAX_FRAME_SIDE || h > MAX_FRAME_SIDE {
        return Err(DrawError::TooLarge { w, h });
    }
    Ok(FrameSize { cs, top, w, h })
}

/// The caption of animation frame `t`.
pub fn frame_label(title: &str, t: usize, displacement: f64) -> String {
    format!("{title}  t = {t}  displacement {displacement:+.2}")
}

/// Draws frame `t` of `tr` on white into `buf`, an RGB buffer of `size` (3 bytes a pixel,
/// rows top to bottom), captioned `label`.
pub fn render_frame(
    tr: &Trajectory,
    t: usize,
    view: (Pos, Pos),
    size: FrameSize,
    label: &str,
    buf: &mut [u8],
) -> Result<(), DrawError> {
    register_font()?;
    let de = |m: String| DrawError::Draw(m);
    let root = BitMapBackend::with_buffer(buf, (size.w, size.h)).into_drawing_area();
    root.fill(&WHITE).map_err(|x| de(x.to_string()))?;
    draw_frame(&root, tr, t, view, size.cs, size.top, label)?;
    root.present().map_err(|x| de(x.to_string()))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_frame_shows_modules_obstacles_and_white_around() {
        let tr = Trajectory {
            frames: vec![
                vec![Pos::new(0, 1), Pos::new(1, 1)],
                vec![Pos::new(1, 1), Pos::new(2, 1)],
            ],
            obstacles: vec![Pos::new(0, 0), Pos::new(1, 0), Pos::new(2, 0)],
            title: "test".into(),
        };
        assert_eq!(tr.displacement(1), 1.0);
        let v = view(&tr);
        assert_eq!(v, (Pos::new(-1, 0), Pos::new(3, 2)));
        let size = frame_size(v).expect("fits");
        assert_eq!((size.w, size.h), (5 * 24 + 12, 26 + 3 * 24 + 16));
        let mut buf = vec![0u8; (size.w * size.h * 3) as usize];
        render_frame(&tr, 1, v, size, &frame_label("test", 1, 1.0), &mut buf).expect("draws");
        let px = |x: i32, y: i32| {
            let i = ((y as u32 * size.w + x as u32) * 3) as usize;
            (buf[i], buf[i + 1], buf[i + 2])
        };
        // Cell centres: column c at x = c * cs + 4 + cs / 2, row r (from the top) at
        // y = top + r * cs + cs / 2. The view starts at x = -1, its top row is y = 2.
        let centre = |p: Pos| ((p.x + 1) * 24 + 16, 26 + (2 - p.y) * 24 + 12);
        let (x, y) = centre(Pos::new(2, 1));
        assert_eq!(px(x, y), (0, 114, 178), "module at (2, 1)");
        let (x, y) = centre(Pos::new(0, 0));
        assert_eq!(px(x, y), (120, 120, 120), "obstacle at (0, 0)");
        let (x, y) = centre(Pos::new(3, 2));
        assert_eq!(px(x, y), (255, 255, 255), "empty cell");
        assert!(matches!(
            frame_size((Pos::new(0, 0), Pos::new(10_000, 0))),
            Err(DrawError::TooLarge { .. })
        ));
    }
}
