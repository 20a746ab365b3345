//! A small plotting module shared by the app's commands: figures of one or more panels
//! (a grid), each with line, dashed-line and scatter series, axis labels, a legend and
//! optional log-scale y axis, written as both PNG and SVG. Text uses an embedded font
//! (Ubuntu Light from `epaint_default_fonts`), so no system fonts are needed.

use std::path::{Path, PathBuf};
use std::sync::Once;

use anyhow::{Context, Result};
use plotters::coord::Shift;
use plotters::prelude::*;

/// How a series is drawn.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Style {
    /// A solid line.
    #[default]
    Line,
    /// A dashed line.
    Dashed,
    /// Points.
    Scatter,
    /// Small points (one pixel radius), for dense clouds.
    Dots,
}

/// One data series.
#[derive(Clone, Debug, Default)]
pub struct Series {
    /// Legend label (empty: not in the legend).
    pub label: String,
    /// The points `(x, y)`; non-finite points are skipped.
    pub points: Vec<(f64, f64)>,
    /// Drawing style.
    pub style: Style,
    /// Palette index (series with the same index share a colour).
    pub color: usize,
}

impl Series {
    /// A solid line.
    pub fn line(label: impl Into<String>, color: usize, points: Vec<(f64, f64)>) -> Self {
        Self { label: label.into(), points, style: Style::Line, color }
    }

    /// A dashed line.
    pub fn dashed(label: impl Into<String>, color: usize, points: Vec<(f64, f64)>) -> Self {
        Self { label: label.into(), points, style: Style::Dashed, color }
    }

    /// Points.
    pub fn scatter(label: impl Into<String>, color: usize, points: Vec<(f64, f64)>) -> Self {
        Self { label: label.into(), points, style: Style::Scatter, color }
    }

    /// Small points, for dense clouds.
    pub fn dots(label: impl Into<String>, color: usize, points: Vec<(f64, f64)>) -> Self {
        Self { label: label.into(), points, style: Style::Dots, color }
    }
}

/// One panel (a set of axes).
#[derive(Clone, Debug, Default)]
pub struct Panel {
    /// Title above the axes.
    pub title: String,
    /// x-axis label.
    pub x_label: String,
    /// y-axis label.
    pub y_label: String,
    /// The series.
    pub series: Vec<Series>,
    /// Log-scale y axis (non-positive values are skipped).
    pub log_y: bool,
    /// Fixed y range (otherwise from the data).
    pub y_range: Option<(f64, f64)>,
    /// Fixed x range (otherwise from the data).
    pub x_range: Option<(f64, f64)>,
}

/// A figure: panels on a grid of `columns` columns.
#[derive(Clone, Debug)]
pub struct Figure {
    /// Panels in reading order.
    pub panels: Vec<Panel>,
    /// Number of columns of the grid.
    pub columns: usize,
    /// Size of one panel in pixels.
    pub panel_size: (u32, u32),
}

impl Figure {
    /// A figure of `panels` on `columns` columns with 560 x 380 px panels.
    pub fn new(panels: Vec<Panel>, columns: usize) -> Self {
        Self { panels, columns: columns.max(1), panel_size: (560, 380) }
    }

    /// Writes `<stem>.png` and `<stem>.svg`; returns both paths.
    pub fn save(&self, stem: &Path) -> Result<(PathBuf, PathBuf)> {
        register_fonts();
        let rows = self.panels.len().div_ceil(self.columns).max(1);
        let size = (self.panel_size.0 * self.columns as u32, self.panel_size.1 * rows as u32);
        let png = stem.with_extension("png");
        let svg = stem.with_extension("svg");
        {
            let root = BitMapBackend::new(&png, size).into_drawing_area();
            self.draw(&root, rows).with_context(|| format!("drawing {}", png.display()))?;
            root.present()
                .map_err(|e| anyhow::anyhow!("{e}"))
                .with_context(|| format!("writing {}", png.display()))?;
        }
        {
            let root = SVGBackend::new(&svg, size).into_drawing_area();
            self.draw(&root, rows).with_context(|| format!("drawing {}", svg.display()))?;
            root.present()
                .map_err(|e| anyhow::anyhow!("{e}"))
                .with_context(|| format!("writing {}", svg.display()))?;
        }
        Ok((png, svg))
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>, rows: usize) -> Result<()> {
        root.fill(&WHITE).map_err(|e| anyhow::anyhow!("{e}"))?;
        let areas = root.split_evenly((rows, self.columns));
        for (panel, area) in self.panels.iter().zip(areas.iter()) {
            draw_panel(panel, area).map_err(|e| anyhow::anyhow!("{e}"))?;
        }
        Ok(())
    }
}

/// A colour of the palette (Tableau 10).
pub fn palette(i: usize) -> RGBColor {
    const P: [(u8, u8, u8); 10] = [
        (31, 119, 180),
        (255, 127, 14),
        (44, 160, 44),
        (214, 39, 40),
        (148, 103, 189),
        (140, 86, 75),
        (227, 119, 194),
        (127, 127, 127),
        (188, 189, 34),
        (23, 190, 207),
    ];
    let (r, g, b) = P[i % P.len()];
    RGBColor(r, g, b)
}

fn register_fonts() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        for style in [FontStyle::Normal, FontStyle::Bold, FontStyle::Italic, FontStyle::Oblique] {
            // The embedded font is a valid TTF; registration cannot fail for it.
            let _ = plotters::style::register_font("sans-serif", style, epaint_default_fonts::UBUNTU_LIGHT);
        }
    });
}

fn finite_points(panel: &Panel, s: &Series) -> Vec<(f64, f64)> {
    s.points
        .iter()
        .copied()
        .filter(|(x, y)| x.is_finite() && y.is_finite() && (!panel.log_y || *y > 0.0))
        .collect()
}

fn ranges(panel: &Panel) -> ((f64, f64), (f64, f64)) {
    let pts: Vec<(f64, f64)> = panel.series.iter().flat_map(|s| finite_points(panel, s)).collect();
    let (mut x0, mut x1, mut y0, mut y1) =
        (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
    for (x, y) in &pts {
        x0 = x0.min(*x);
        x1 = x1.max(*x);
        y0 = y0.min(*y);
        y1 = y1.max(*y);
    }
    if pts.is_empty() {
        (x0, x1, y0, y1) = (0.0, 1.0, if panel.log_y { 0.1 } else { 0.0 }, 1.0);
    }
    if let Some(r) = panel.y_range {
        (y0, y1) = r;
    }
    if let Some(r) = panel.x_range {
        (x0, x1) = r;
    }
    if x1 <= x0 {
        x1 = x0 + 1.0;
    }
    if panel.log_y {
        if y1 <= y0 {
            y1 = y0 * 10.0;
        }
        ((x0, x1), (y0 / 1.5, y1 * 1.5))
    } else {
        let pad = if y1 > y0 { 0.05 * (y1 - y0) } else { 0.5 * y0.abs().max(1e-12) };
        ((x0, x1), (y0 - pad, y1 + pad))
    }
}

macro_rules! draw_with {
    ($area:expr, $panel:expr, $xr:expr, $yr:expr, $panel_x_span:expr, $panel_y_span:expr) => {{
        let mut chart = ChartBuilder::on($area)
            .caption(&$panel.title, ("sans-serif", 18))
            .margin(12)
            .x_label_area_size(38)
            .y_label_area_size(72)
            .build_cartesian_2d($xr, $yr)?;
        let (x_span, y_span, log_y) = ($panel_x_span, $panel_y_span, $panel.log_y);
        let x_fmt = move |v: &f64| tick_label(*v, x_span);
        let y_fmt = move |v: &f64| if log_y { log_tick_label(*v) } else { tick_label(*v, y_span) };
        chart
            .configure_mesh()
            .x_label_formatter(&x_fmt)
            .y_label_formatter(&y_fmt)
            .x_desc(&$panel.x_label)
            .y_desc(&$panel.y_label)
            .label_style(("sans-serif", 13))
            .axis_desc_style(("sans-serif", 14))
            .light_line_style(RGBColor(235, 235, 235))
            .draw()?;
        let mut any_label = false;
        for s in &$panel.series {
            let color = palette(s.color);
            let pts = finite_points($panel, s);
            let anno = match s.style {
                Style::Line => chart.draw_series(LineSeries::new(pts, color.stroke_width(2)))?,
                Style::Dashed => {
                    chart.draw_series(DashedLineSeries::new(pts, 6, 4, color.stroke_width(2)))?
                }
                Style::Scatter => {
                    chart.draw_series(pts.into_iter().map(|p| Circle::new(p, 2, color.filled())))?
                }
                Style::Dots => {
                    chart.draw_series(pts.into_iter().map(|p| Circle::new(p, 1, color.filled())))?
                }
            };
            if !s.label.is_empty() {
                any_label = true;
                anno.label(s.label.clone())
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2)));
            }
        }
        if any_label {
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.85))
                .border_style(RGBColor(180, 180, 180))
                .label_font(("sans-serif", 13))
                .position(SeriesLabelPosition::UpperRight)
                .draw()?;
        }
    }};
}

/// A tick label with as many decimals as an axis of extent `span` needs to tell its ticks
/// apart (about a tenth of the span), in scientific notation for very large or small values.
fn tick_label(v: f64, span: f64) -> String {
    let step = (span / 10.0).abs();
    if v == 0.0 || !v.is_finite() || !(step > 0.0 && step.is_finite()) {
        return if v == 0.0 { "0".into() } else { format!("{v}") };
    }
    let a = v.abs();
    if !(1e-3..1e5).contains(&a) {
        // Significant digits to resolve `step` at the magnitude of `v`.
        let digits = ((a / step).log10().ceil() as i64).clamp(1, 12) as usize;
        return trim_exponent(&format!("{:.*e}", digits - 1, v));
    }
    let decimals = (-step.log10()).ceil().clamp(0.0, 12.0) as usize;
    format!("{v:.decimals$}")
}

/// A tick label on a logarithmic axis: two significant digits at most, e.g. `1e-4`, `2.5e-3`.
fn log_tick_label(v: f64) -> String {
    if !(v.is_finite() && v > 0.0) {
        return format!("{v}");
    }
    if (1e-2..1e4).contains(&v) {
        let decimals = (1.0 - v.log10().floor()).max(0.0) as usize;
        let text = format!("{v:.decimals$}");
        return if text.contains('.') {
            text.trim_end_matches('0').trim_end_matches('.').into()
        } else {
            text
        };
    }
    trim_exponent(&format!("{v:.1e}"))
}

/// `1.0e-4` -> `1e-4`, `2.50e3` -> `2.5e3`.
fn trim_exponent(text: &str) -> String {
    match text.split_once('e') {
        Some((mantissa, exponent)) if mantissa.contains('.') => {
            format!("{}e{exponent}", mantissa.trim_end_matches('0').trim_end_matches('.'))
        }
        _ => text.into(),
    }
}

fn draw_panel<DB: DrawingBackend>(
    panel: &Panel,
    area: &DrawingArea<DB, Shift>,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let ((x0, x1), (y0, y1)) = ranges(panel);
    if panel.log_y {
        draw_with!(area, panel, x0..x1, (y0..y1).log_scale(), x1 - x0, y1 - y0);
    } else {
        draw_with!(area, panel, x0..x1, y0..y1, x1 - x0, y1 - y0);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    #[test]
    fn tick_labels_tell_close_ticks_apart_and_stay_short() {
        use super::{log_tick_label, tick_label};
        // An axis spanning 1.00000 .. 1.00004 (the learned B's diagonal): distinct labels.
        let labels: Vec<String> = (0..5).map(|k| tick_label(1.0 + 1e-5 * k as f64, 4e-5)).collect();
        assert_eq!(labels, ["1.000000", "1.000010", "1.000020", "1.000030", "1.000040"]);
        assert_eq!(tick_label(20.0, 100.0), "20");
        assert_eq!(tick_label(0.25, 0.5), "0.25");
        assert_eq!(tick_label(2.0e-5, 1e-4), "2e-5");
        assert_eq!(log_tick_label(9.99999999e-5), "1e-4");
        assert_eq!(log_tick_label(0.5), "0.5");
        assert_eq!(log_tick_label(100.0), "100");
        assert_eq!(log_tick_label(2.5e-7), "2.5e-7");
    }

    use super::*;

    #[test]
    fn writes_png_and_svg_with_text() {
        let dir = std::env::temp_dir().join(format!("hamnav-plot-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let pts: Vec<(f64, f64)> = (1..50).map(|i| (i as f64, 1.0 / i as f64)).collect();
        let fig = Figure::new(
            vec![
                Panel {
                    title: "log".into(),
                    x_label: "iteration".into(),
                    y_label: "loss".into(),
                    log_y: true,
                    series: vec![
                        Series::line("train", 0, pts.clone()),
                        Series::dashed("test", 1, pts.clone()),
                    ],
                    ..Default::default()
                },
                Panel {
                    title: "linear".into(),
                    series: vec![Series::scatter("pts", 2, pts)],
                    ..Default::default()
                },
            ],
            2,
        );
        let (png, svg) = fig.save(&dir.join("fig")).unwrap();
        assert!(std::fs::metadata(&png).unwrap().len() > 1000);
        let s = std::fs::read_to_string(&svg).unwrap();
        assert!(s.contains("iteration") && s.contains("train"));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
