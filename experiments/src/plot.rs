//! PNG plots of the experiments, with a bundled font (DejaVu Sans, `world/assets/`,
//! Bitstream Vera license) so that they have readable text on a machine with no system
//! fonts.
//!
//! - [`reward_plot`]: learning curves, the mean over runs of each run's smoothed reward with
//!   a band of one standard error across runs, and horizontal reference lines (the
//!   hand-coded policy).
//! - [`errorbar_plot`]: a quantity against the number of modules, mean with error bars of
//!   one standard error (convergence times, Fig. 2b).

use plotters::prelude::*;
use std::path::Path;

/// The bundled font (`world::draw` holds it: the robot's picture uses it too).
pub use world::draw::{FAMILY, FONT};

#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    #[error("the bundled font does not load")]
    Font,
    #[error("{path}: cannot draw: {message}")]
    Draw { path: String, message: String },
    #[error("{what}: nothing to plot")]
    Empty { what: String },
}

/// Registers the bundled font (once per process).
pub fn register_font() -> Result<(), PlotError> {
    world::draw::register_font().map_err(|_| PlotError::Font)
}

/// The colours of the series, in order (colour-blind friendly: Okabe-Ito).
pub const PALETTE: [RGBColor; 7] = [
    RGBColor(0, 114, 178),   // blue
    RGBColor(213, 94, 0),    // vermilion
    RGBColor(0, 158, 115),   // green
    RGBColor(204, 121, 167), // purple
    RGBColor(230, 159, 0),   // orange
    RGBColor(86, 180, 233),  // sky blue
    RGBColor(0, 0, 0),       // black
];

/// One learning curve: mean and standard error at each x.
#[derive(Clone, Debug, PartialEq)]
pub struct Band {
    pub label: String,
    pub x: Vec<f64>,
    pub mean: Vec<f64>,
    pub se: Vec<f64>,
}

/// A horizontal reference line.
#[derive(Clone, Debug, PartialEq)]
pub struct HLine {
    pub label: String,
    pub y: f64,
}

/// One series of points with error bars.
#[derive(Clone, Debug, PartialEq)]
pub struct ErrorSeries {
    pub label: String,
    /// (x, mean, standard error).
    pub points: Vec<(f64, f64, f64)>,
}

fn draw_err<E: std::fmt::Display>(path: &Path) -> impl Fn(E) -> PlotError + '_ {
    move |e| PlotError::Draw {
        path: path.display().to_string(),
        message: e.to_string(),
    }
}

fn padded(lo: f64, hi: f64) -> (f64, f64) {
    let (lo, hi) = if lo.is_finite() && hi.is_finite() {
        (lo, hi)
    } else {
        (0.0, 1.0)
    };
    let span = (hi - lo).abs().max(1e-9);
    (lo - 0.05 * span, hi + 0.05 * span)
}

/// Draws learning curves with standard-error bands and reference lines into a PNG.
pub fn reward_plot(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    bands: &[Band],
    lines: &[HLine],
) -> Result<(), PlotError> {
    register_font()?;
    if bands.iter().all(|b| b.x.is_empty()) {
        return Err(PlotError::Empty {
            what: title.to_string(),
        });
    }
    let err = draw_err(path);
    let x_max = bands
        .iter()
        .flat_map(|b| b.x.iter().copied())
        .fold(1.0f64, f64::max);
    let mut y_lo = f64::INFINITY;
    let mut y_hi = f64::NEG_INFINITY;
    for b in bands {
        for (m, s) in b.mean.iter().zip(&b.se) {
            y_lo = y_lo.min(m - s);
            y_hi = y_hi.max(m + s);
        }
    }
    for l in lines {
        y_lo = y_lo.min(l.y);
        y_hi = y_hi.max(l.y);
    }
    let (y_lo, y_hi) = padded(y_lo.min(0.0), y_hi);
    let root = BitMapBackend::new(path, (1000, 640)).into_drawing_area();
    root.fill(&WHITE).map_err(&err)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, (FAMILY, 24))
        .margin(16)
        .x_label_area_size(48)
        .y_label_area_size(64)
        .build_cartesian_2d(0.0..x_max, y_lo..y_hi)
        .map_err(&err)?;
    chart
        .configure_mesh()
        .x_desc(x_label)
        .y_desc(y_label)
        .x_label_formatter(&|x| format!("{x:.0}"))
        .label_style((FAMILY, 16))
        .axis_desc_style((FAMILY, 18))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()
        .map_err(&err)?;
    for (i, b) in bands.iter().enumerate() {
        let c = PALETTE[i % PALETTE.len()];
        let upper: Vec<(f64, f64)> =
            b.x.iter()
                .zip(b.mean.iter().zip(&b.se))
                .map(|(&x, (&m, &s))| (x, m + s))
                .collect();
        let lower: Vec<(f64, f64)> =
            b.x.iter()
                .zip(b.mean.iter().zip(&b.se))
                .map(|(&x, (&m, &s))| (x, m - s))
                .rev()
                .collect();
        let poly: Vec<(f64, f64)> = upper.into_iter().chain(lower).collect();
        chart
            .draw_series(std::iter::once(Polygon::new(poly, c.mix(0.2).filled())))
            .map_err(&err)?;
        chart
            .draw_series(LineSeries::new(
                b.x.iter().copied().zip(b.mean.iter().copied()),
                c.stroke_width(2),
            ))
            .map_err(&err)?
            .label(b.label.clone())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], c.stroke_width(3)));
    }
    for (i, l) in lines.iter().enumerate() {
        let c = PALETTE[(bands.len() + i) % PALETTE.len()];
        let style = ShapeStyle {
            color: c.to_rgba(),
            filled: false,
            stroke_width: 2,
        };
        chart
            .draw_series(DashedLineSeries::new(
                vec![(0.0, l.y), (x_max, l.y)],
                10,
                6,
                style,
            ))
            .map_err(&err)?
            .label(l.label.clone())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], c.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::LowerRight)
        .background_style(WHITE.mix(0.9))
        .border_style(BLACK)
        .label_font((FAMILY, 16))
        .draw()
        .map_err(&err)?;
    root.present().map_err(&err)?;
    Ok(())
}

/// Draws series of means with standard-error bars against x into a PNG.
pub fn errorbar_plot(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[ErrorSeries],
    legend: SeriesLabelPosition,
) -> Result<(), PlotError> {
    errorbar_plot_named(path, title, x_label, y_label, series, legend, &[])
}

/// [`errorbar_plot`] with categories on the x axis: x = 1, 2, ... is labelled
/// `x_names[0]`, `x_names[1]`, ... (no names: the numbers).
pub fn errorbar_plot_named(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[ErrorSeries],
    legend: SeriesLabelPosition,
    x_names: &[String],
) -> Result<(), PlotError> {
    register_font()?;
    let all: Vec<(f64, f64, f64)> = series
        .iter()
        .flat_map(|s| s.points.iter().copied())
        .collect();
    if all.is_empty() {
        return Err(PlotError::Empty {
            what: title.to_string(),
        });
    }
    let err = draw_err(path);
    let (x_lo, x_hi) = padded(
        all.iter().map(|p| p.0).fold(f64::INFINITY, f64::min),
        all.iter().map(|p| p.0).fold(f64::NEG_INFINITY, f64::max),
    );
    let y_hi = all
        .iter()
        .map(|p| p.1 + p.2)
        .fold(f64::NEG_INFINITY, f64::max);
    let (_, y_hi) = padded(0.0, y_hi);
    let root = BitMapBackend::new(path, (1000, 640)).into_drawing_area();
    root.fill(&WHITE).map_err(&err)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, (FAMILY, 24))
        .margin(16)
        .x_label_area_size(48)
        .y_label_area_size(72)
        .build_cartesian_2d(x_lo..x_hi, 0.0..y_hi)
        .map_err(&err)?;
    chart
        .configure_mesh()
        .x_desc(x_label)
        .y_desc(y_label)
        .x_labels(if x_names.is_empty() {
            10
        } else {
            x_names.len() + 2
        })
        .x_label_formatter(&|x| {
            let i = x.round();
            match x_names.get((i as usize).wrapping_sub(1)) {
                Some(name) if (x - i).abs() < 1e-6 => name.clone(),
                _ if x_names.is_empty() => format!("{x:.0}"),
                _ => String::new(),
            }
        })
        .y_label_formatter(&|y| {
            if y_hi >= 100.0 {
                format!("{y:.0}")
            } else {
                format!("{y:.1}")
            }
        })
        .label_style((FAMILY, 16))
        .axis_desc_style((FAMILY, 18))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()
        .map_err(&err)?;
    let n = series.len().max(1) as f64;
    // Offsets keep the error bars of different series apart at the same x.
    let dx = (x_hi - x_lo) * 0.006;
    for (i, s) in series.iter().enumerate() {
        let c = PALETTE[i % PALETTE.len()];
        let off = (i as f64 - (n - 1.0) / 2.0) * dx;
        let pts: Vec<(f64, f64, f64)> = s.points.iter().map(|&(x, m, e)| (x + off, m, e)).collect();
        chart
            .draw_series(LineSeries::new(
                pts.iter().map(|p| (p.0, p.1)),
                c.stroke_width(2),
            ))
            .map_err(&err)?
            .label(s.label.clone())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], c.stroke_width(3)));
        chart
            .draw_series(pts.iter().map(|&(x, m, e)| {
                ErrorBar::new_vertical(x, (m - e).max(0.0), m, m + e, c.stroke_width(2), 10)
            }))
            .map_err(&err)?;
        chart
            .draw_series(
                pts.iter()
                    .map(|&(x, m, _)| Circle::new((x, m), 4, c.filled())),
            )
            .map_err(&err)?;
    }
    chart
        .configure_series_labels()
        .position(legend)
        .background_style(WHITE.mix(0.9))
        .border_style(BLACK)
        .label_font((FAMILY, 16))
        .draw()
        .map_err(&err)?;
    root.present().map_err(&err)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plots_are_written() {
        let dir =
            std::env::temp_dir().join(format!("coordinator-plot-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("tmp");
        let x: Vec<f64> = (0..50).map(f64::from).collect();
        let bands = vec![Band {
            label: "GAPS".into(),
            mean: x.iter().map(|v| v / 5.0).collect(),
            se: x.iter().map(|_| 0.5).collect(),
            x: x.clone(),
        }];
        let p = dir.join("r.png");
        reward_plot(
            &p,
            "test",
            "episode",
            "reward",
            &bands,
            &[HLine {
                label: "hand-coded".into(),
                y: 7.0,
            }],
        )
        .expect("draws");
        assert!(std::fs::metadata(&p).expect("file").len() > 1000);
        let p = dir.join("e.png");
        let s = vec![ErrorSeries {
            label: "GAPS".into(),
            points: vec![(4.0, 100.0, 10.0), (6.0, 300.0, 30.0)],
        }];
        errorbar_plot(
            &p,
            "test",
            "modules",
            "episodes",
            &s,
            SeriesLabelPosition::UpperLeft,
        )
        .expect("draws");
        assert!(std::fs::metadata(&p).expect("file").len() > 1000);
        assert!(reward_plot(&p, "x", "x", "y", &[], &[]).is_err());
        std::fs::remove_dir_all(&dir).ok();
    }
}
