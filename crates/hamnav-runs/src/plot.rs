//! A small plotting module shared by the app's commands: figures of one or more panels
//! (a grid), each with line, dashed-line and scatter series, axis labels, a legend and
//! optional log-scale y axis, written as both PNG and SVG. Text uses an embedded font
//! (Ubuntu Light from `epaint_default_fonts`), so no system fonts are needed.

use std::path::{Path, PathBuf};
use std::sync::Once;

use anyhow::{Context, Result};
use plotters::coord::Shift;
use plotters::prelude::*;

/// A marker shape (for single points such as a start or a goal).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Marker {
    /// A filled circle.
    Circle,
    /// A filled square.
    Square,
    /// A filled triangle pointing up.
    Triangle,
    /// A filled diamond.
    Diamond,
    /// A filled five-pointed star.
    Star,
}

/// How a series is drawn.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum Style {
    /// A solid line.
    #[default]
    Line,
    /// A dashed line.
    Dashed,
    /// A dotted line.
    Dotted,
    /// Points.
    Scatter,
    /// Small points (one pixel radius), for dense clouds.
    Dots,
    /// A large marker with a black outline at each point.
    Marker(Marker),
    /// Filled polygons ([`Series::shapes`], in data coordinates: true sizes) with an outline.
    Filled,
}

/// What a legend entry shows: its glyph and colour. Two entries of one panel with the same
/// key cannot be told apart ([`Figure::legend_clashes`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct LegendKey {
    /// The glyph: scatter and dot clouds share one (a few points).
    pub glyph: Style,
    /// The colour, as drawn.
    pub rgb: (u8, u8, u8),
}

/// One data series.
#[derive(Clone, Debug, Default)]
pub struct Series {
    /// Legend label (empty: not in the legend).
    pub label: String,
    /// The points `(x, y)`; non-finite points are skipped.
    pub points: Vec<(f64, f64)>,
    /// The polygons of a [`Style::Filled`] series (each a list of vertices).
    pub shapes: Vec<Vec<(f64, f64)>>,
    /// Drawing style.
    pub style: Style,
    /// Palette index (series with the same index share a colour).
    pub color: usize,
}

impl Series {
    /// A solid line.
    pub fn line(label: impl Into<String>, color: usize, points: Vec<(f64, f64)>) -> Self {
        Self { label: label.into(), points, style: Style::Line, color, shapes: vec![] }
    }

    /// A dashed line.
    pub fn dashed(label: impl Into<String>, color: usize, points: Vec<(f64, f64)>) -> Self {
        Self { label: label.into(), points, style: Style::Dashed, color, shapes: vec![] }
    }

    /// Points.
    pub fn scatter(label: impl Into<String>, color: usize, points: Vec<(f64, f64)>) -> Self {
        Self { label: label.into(), points, style: Style::Scatter, color, shapes: vec![] }
    }

    /// Small points, for dense clouds.
    pub fn dots(label: impl Into<String>, color: usize, points: Vec<(f64, f64)>) -> Self {
        Self { label: label.into(), points, style: Style::Dots, color, shapes: vec![] }
    }

    /// A large outlined marker at each point.
    pub fn marker(label: impl Into<String>, color: usize, marker: Marker, points: Vec<(f64, f64)>) -> Self {
        Self { label: label.into(), points, style: Style::Marker(marker), color, shapes: vec![] }
    }

    /// Filled polygons at their true size (data coordinates).
    pub fn filled(label: impl Into<String>, color: usize, shapes: Vec<Vec<(f64, f64)>>) -> Self {
        Self { label: label.into(), points: vec![], style: Style::Filled, color, shapes }
    }

    /// The `k`-th of a family of lines (one per row of a table, say): the palette's colours
    /// solid, then dashed, then dotted, so that the first 30 differ ([`cycled_style`]).
    pub fn cycled(label: impl Into<String>, k: usize, points: Vec<(f64, f64)>) -> Self {
        let (style, color) = cycled_style(k);
        Self { label: label.into(), points, style, color, shapes: vec![] }
    }

    /// What its legend entry shows.
    pub fn legend_key(&self) -> LegendKey {
        let glyph = match self.style {
            Style::Dots => Style::Scatter,
            s => s,
        };
        let RGBColor(r, g, b) = palette(self.color);
        LegendKey { glyph, rgb: (r, g, b) }
    }
}

/// The `k`-th of the [`cycled_style`]s that are not in `reserved` (the styles other series of
/// the panel use).
pub fn cycled_style_except(k: usize, reserved: &[(Style, usize)]) -> (Style, usize) {
    (0..30 * (k + 2)).map(cycled_style).filter(|s| !reserved.contains(s)).nth(k).unwrap_or((Style::Line, 0))
}

/// The `k`-th style of [`Series::cycled`]: colour `k mod 10`, solid for `k < 10`, dashed for
/// the next 10, dotted for the 10 after (then again).
pub fn cycled_style(k: usize) -> (Style, usize) {
    let style = match (k / PALETTE.len()) % 3 {
        0 => Style::Line,
        1 => Style::Dashed,
        _ => Style::Dotted,
    };
    (style, k % PALETTE.len())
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
    /// The legend right of the axes (for maps, whose every corner holds data) instead of in
    /// their upper-right corner.
    pub legend_outside: bool,
}

impl Panel {
    /// The legend: the labelled series' labels and what each entry shows, in order.
    pub fn legend(&self) -> Vec<(String, LegendKey)> {
        self.series
            .iter()
            .filter(|s| !s.label.is_empty())
            .map(|s| (s.label.clone(), s.legend_key()))
            .collect()
    }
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

    /// The legend entries of one panel that look alike (the same glyph in the same colour),
    /// one line per pair naming the panel and both labels; empty when every entry of every
    /// panel can be told from the others.
    pub fn legend_clashes(&self) -> Vec<String> {
        let mut out = Vec::new();
        for panel in &self.panels {
            let legend = panel.legend();
            for (i, (a, ka)) in legend.iter().enumerate() {
                for (b, kb) in &legend[i + 1..] {
                    if ka == kb {
                        out.push(format!(
                            "panel '{}': '{a}' and '{b}' are both drawn {:?} in rgb{:?}",
                            panel.title, ka.glyph, ka.rgb
                        ));
                    }
                }
            }
        }
        out
    }

    /// Writes `<stem>.png` and `<stem>.svg`; returns both paths. A debug build (every test)
    /// refuses a figure whose legend has two entries that look alike
    /// ([`Figure::legend_clashes`]): that is a bug of the plot, not of the data.
    pub fn save(&self, stem: &Path) -> Result<(PathBuf, PathBuf)> {
        #[cfg(debug_assertions)]
        {
            let clashes = self.legend_clashes();
            if !clashes.is_empty() {
                anyhow::bail!("{}: legend entries that look alike: {}", stem.display(), clashes.join("; "));
            }
        }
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

/// The palette (Tableau 10): blue, orange, green, red, purple, brown, pink, grey, olive, cyan.
const PALETTE: [(u8, u8, u8); 10] = [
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

/// A colour of the palette (Tableau 10; the index wraps around).
pub fn palette(i: usize) -> RGBColor {
    let (r, g, b) = PALETTE[i % PALETTE.len()];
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

fn finite_shapes(panel: &Panel, s: &Series) -> Vec<Vec<(f64, f64)>> {
    s.shapes
        .iter()
        .map(|shape| {
            shape
                .iter()
                .copied()
                .filter(|(x, y)| x.is_finite() && y.is_finite() && (!panel.log_y || *y > 0.0))
                .collect::<Vec<_>>()
        })
        .filter(|shape| !shape.is_empty())
        .collect()
}

fn ranges(panel: &Panel) -> ((f64, f64), (f64, f64)) {
    let pts: Vec<(f64, f64)> = panel
        .series
        .iter()
        .flat_map(|s| {
            finite_points(panel, s).into_iter().chain(finite_shapes(panel, s).into_iter().flatten())
        })
        .collect();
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
        let legend: Vec<(String, Style, RGBColor)> = $panel
            .series
            .iter()
            .filter(|s| !s.label.is_empty())
            .map(|s| (s.label.clone(), s.style, palette(s.color)))
            .collect();
        let legend_w = legend_width(&$area, &legend)?;
        let right = if $panel.legend_outside && legend_w > 0 { legend_w + 24 } else { 12 };
        let mut chart = ChartBuilder::on($area)
            .caption(&$panel.title, ("sans-serif", 18))
            .margin(12)
            .margin_right(right)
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
        for s in &$panel.series {
            let color = palette(s.color);
            let pts = finite_points($panel, s);
            match s.style {
                Style::Line => {
                    chart.draw_series(LineSeries::new(pts, color.stroke_width(2)))?;
                }
                Style::Dashed => {
                    chart.draw_series(DashedLineSeries::new(pts, 7, 5, color.stroke_width(2)))?;
                }
                Style::Dotted => {
                    chart.draw_series(DashedLineSeries::new(pts, 2, 4, color.stroke_width(2)))?;
                }
                Style::Scatter => {
                    chart.draw_series(pts.into_iter().map(|p| Circle::new(p, 2, color.filled())))?;
                }
                Style::Dots => {
                    chart.draw_series(pts.into_iter().map(|p| Circle::new(p, 1, color.filled())))?;
                }
                Style::Marker(m) => {
                    for p in pts {
                        let anchor = chart.backend_coord(&p);
                        draw_marker(&$area, m, anchor, 7, color)?;
                    }
                }
                Style::Filled => {
                    let shapes = finite_shapes($panel, s);
                    let fill = color.mix(0.55).filled();
                    chart.draw_series(
                        shapes.iter().filter(|p| p.len() >= 3).map(|p| Polygon::new(p.clone(), fill)),
                    )?;
                    chart.draw_series(shapes.into_iter().map(|mut p| {
                        if let Some(&first) = p.first() {
                            p.push(first);
                        }
                        PathElement::new(p, color.stroke_width(1))
                    }))?;
                }
            }
        }
        let (xs, ys) = chart.plotting_area().get_pixel_range();
        let (bx, by) = $area.get_base_pixel();
        let corner = if $panel.legend_outside {
            (xs.end - bx + 12, ys.start - by)
        } else {
            (xs.end - bx - 10 - legend_w, ys.start - by + 10)
        };
        draw_legend(&$area, &legend, corner, legend_w)?;
    }};
}

/// Draws a marker of half-size `r` px centred on the pixel `c` (of `area`, in the backend's
/// coordinates: the chart's `backend_coord`), filled with `color`, outlined in black.
fn draw_marker<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    marker: Marker,
    c: (i32, i32),
    r: i32,
    color: RGBColor,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let (bx, by) = area.get_base_pixel();
    let (x, y) = (c.0 - bx, c.1 - by);
    let outline = BLACK.stroke_width(1);
    let poly: Vec<(i32, i32)> = match marker {
        Marker::Circle => {
            area.draw(&Circle::new((x, y), r, color.filled()))?;
            return area.draw(&Circle::new((x, y), r, outline));
        }
        Marker::Square => vec![(x - r, y - r), (x + r, y - r), (x + r, y + r), (x - r, y + r)],
        Marker::Triangle => vec![(x, y - r - 1), (x + r + 1, y + r), (x - r - 1, y + r)],
        Marker::Diamond => vec![(x, y - r - 1), (x + r + 1, y), (x, y + r + 1), (x - r - 1, y)],
        Marker::Star => (0..10)
            .map(|k| {
                let a = std::f64::consts::PI * (k as f64 / 5.0 - 0.5);
                let rr = if k % 2 == 0 { r as f64 * 1.5 } else { r as f64 * 0.65 };
                (x + (rr * a.cos()).round() as i32, y + (rr * a.sin()).round() as i32)
            })
            .collect(),
    };
    area.draw(&Polygon::new(poly.clone(), color.filled()))?;
    let mut closed = poly;
    closed.push(closed[0]);
    area.draw(&PathElement::new(closed, outline))
}

/// The legend's glyph of a style, 24 px wide, its left end at `(x, y)` (pixels of `area`).
fn draw_glyph<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    style: Style,
    (x, y): (i32, i32),
    color: RGBColor,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let stroke = color.stroke_width(2);
    let pieces = |spans: &[(i32, i32)]| -> Vec<Vec<(i32, i32)>> {
        spans.iter().map(|&(a, b)| vec![(x + a, y), (x + b, y)]).collect()
    };
    let segments = match style {
        Style::Line => pieces(&[(0, 24)]),
        Style::Dashed => pieces(&[(0, 7), (12, 19)]),
        Style::Dotted => pieces(&[(0, 2), (6, 8), (12, 14), (18, 20)]),
        Style::Scatter | Style::Dots => {
            for dx in [3, 12, 21] {
                area.draw(&Circle::new((x + dx, y), 2, color.filled()))?;
            }
            return Ok(());
        }
        Style::Marker(m) => {
            let (bx, by) = area.get_base_pixel();
            return draw_marker(area, m, (x + 12 + bx, y + by), 6, color);
        }
        Style::Filled => {
            area.draw(&Rectangle::new([(x, y - 6), (x + 24, y + 6)], color.mix(0.55).filled()))?;
            return area.draw(&Rectangle::new([(x, y - 6), (x + 24, y + 6)], color.stroke_width(1)));
        }
    };
    for s in segments {
        area.draw(&PathElement::new(s, stroke))?;
    }
    Ok(())
}

fn legend_font() -> TextStyle<'static> {
    ("sans-serif", 13).into_font().color(&BLACK)
}

/// The legend box's width in pixels (0 with no entries).
fn legend_width<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    entries: &[(String, Style, RGBColor)],
) -> Result<i32, DrawingAreaErrorKind<DB::ErrorType>> {
    if entries.is_empty() {
        return Ok(0);
    }
    let font = legend_font();
    let mut text_w = 0;
    for (label, _, _) in entries {
        let (w, _) = area.estimate_text_size(label, &font)?;
        text_w = text_w.max(w as i32);
    }
    Ok(8 + 24 + 8 + text_w + 8)
}

/// The legend: one row per entry (its glyph, then its label) in a box `w` px wide whose
/// upper-left corner is `corner` (pixels of `area`).
fn draw_legend<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    entries: &[(String, Style, RGBColor)],
    corner: (i32, i32),
    w: i32,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    if entries.is_empty() {
        return Ok(());
    }
    let font = legend_font();
    let row = 18;
    let h = 6 + row * entries.len() as i32 + 2;
    let (x0, y0) = corner;
    let x1 = x0 + w;
    area.draw(&Rectangle::new([(x0, y0), (x1, y0 + h)], WHITE.mix(0.88).filled()))?;
    area.draw(&Rectangle::new([(x0, y0), (x1, y0 + h)], RGBColor(180, 180, 180).stroke_width(1)))?;
    for (k, (label, style, color)) in entries.iter().enumerate() {
        let y = y0 + 6 + row * k as i32 + row / 2 - 2;
        draw_glyph(area, *style, (x0 + 8, y), *color)?;
        area.draw(&Text::new(label.clone(), (x0 + 8 + 24 + 8, y - 7), font.clone()))?;
    }
    Ok(())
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
    fn legend_clashes_name_the_entries_that_look_alike() {
        let panel = |series| Figure::new(vec![Panel { title: "p".into(), series, ..Default::default() }], 1);
        let pts = vec![(0.0, 0.0), (1.0, 1.0)];
        // The clashes: one colour for two scatter entries, two lines of one colour.
        let fig = panel(vec![
            Series::scatter("start", 3, pts.clone()),
            Series::dots("LiDAR returns", 3, pts.clone()),
            Series::line("first plan", 0, pts.clone()),
            Series::line("last plan", 0, pts.clone()),
            Series::line("", 0, pts.clone()),
        ]);
        let clashes = fig.legend_clashes();
        assert_eq!(clashes.len(), 2, "{clashes:?}");
        assert!(clashes[0].contains("'start' and 'LiDAR returns'"), "{clashes:?}");
        assert!(clashes[1].contains("'first plan' and 'last plan'"), "{clashes:?}");
        // A dashed line, a marker or another colour tells them apart.
        let fig = panel(vec![
            Series::line("first plan", 0, pts.clone()),
            Series::dashed("last plan", 0, pts.clone()),
            Series::marker("start", 3, Marker::Triangle, pts.clone()),
            Series::scatter("returns", 3, pts.clone()),
            Series::filled("obstacles", 3, vec![pts.clone()]),
        ]);
        assert!(fig.legend_clashes().is_empty(), "{:?}", fig.legend_clashes());
        // The palette wraps: colour 10 is colour 0.
        assert_eq!(
            panel(vec![Series::line("a", 0, pts.clone()), Series::line("b", 10, pts)]).legend_clashes().len(),
            1
        );
        let dir = std::env::temp_dir().join(format!("hamnav-plot-clash-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        if cfg!(debug_assertions) {
            let err = fig_with_clash().save(&dir.join("clash")).unwrap_err();
            assert!(format!("{err:#}").contains("'a' and 'b'"), "{err:#}");
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }

    fn fig_with_clash() -> Figure {
        let pts = vec![(0.0, 0.0), (1.0, 1.0)];
        Figure::new(
            vec![Panel {
                series: vec![Series::line("a", 1, pts.clone()), Series::line("b", 1, pts)],
                ..Default::default()
            }],
            1,
        )
    }

    #[test]
    fn cycled_styles_differ_for_thirty_series() {
        let styles: std::collections::HashSet<LegendKey> =
            (0..30).map(|k| Series::cycled("s", k, vec![]).legend_key()).collect();
        assert_eq!(styles.len(), 30);
        let reserved = [(Style::Dashed, 7)];
        let kept: Vec<(Style, usize)> = (0..29).map(|k| cycled_style_except(k, &reserved)).collect();
        assert!(!kept.contains(&(Style::Dashed, 7)));
        assert_eq!(kept.iter().collect::<std::collections::HashSet<_>>().len(), 29);
    }

    #[test]
    fn every_style_draws_with_its_legend_inside_or_outside() {
        let dir = std::env::temp_dir().join(format!("hamnav-plot-styles-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let pts: Vec<(f64, f64)> = (0..20).map(|i| (i as f64, (i as f64 * 0.3).sin())).collect();
        let square = vec![(2.0, -0.5), (4.0, -0.5), (4.0, 0.5), (2.0, 0.5)];
        let mut series = vec![
            Series::line("line", 0, pts.clone()),
            Series::dashed("dashed", 1, pts.clone()),
            Series { style: Style::Dotted, ..Series::line("dotted", 2, pts.clone()) },
            Series::scatter("scatter", 3, pts.clone()),
            Series::dots("dots", 4, pts.clone()),
            Series::filled("filled", 5, vec![square, vec![(6.0, 0.0), (7.0, 0.2)]]),
        ];
        for (k, m) in [Marker::Circle, Marker::Square, Marker::Triangle, Marker::Diamond, Marker::Star]
            .into_iter()
            .enumerate()
        {
            series.push(Series::marker(format!("{m:?}"), 6 + k, m, vec![(k as f64 * 3.0, 0.8)]));
        }
        for outside in [false, true] {
            let fig = Figure::new(
                vec![Panel {
                    title: "styles".into(),
                    series: series.clone(),
                    legend_outside: outside,
                    ..Default::default()
                }],
                1,
            );
            assert!(fig.legend_clashes().is_empty(), "{:?}", fig.legend_clashes());
            let (png, svg) = fig.save(&dir.join(format!("styles-{outside}"))).unwrap();
            assert!(std::fs::metadata(&png).unwrap().len() > 1000);
            let text = std::fs::read_to_string(&svg).unwrap();
            assert!(
                text.contains("Diamond") && text.contains("<polygon"),
                "the legend and the filled shapes"
            );
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }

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
