//! Figures: panels of line series (and shaded bands), drawn with plotters to SVG and PNG.
//!
//! The PNG text is rasterized with the bundled DejaVu Sans (`assets/`, Bitstream Vera
//! license), so figures look the same on a machine without system fonts.

use crate::ReportError;
use plotters::coord::Shift;
use plotters::prelude::*;
use serde::Serialize;
use std::sync::Once;

/// One curve of a panel.
#[derive(Debug, Clone, Serialize)]
pub struct Series {
    /// legend label
    pub name: String,
    /// `(x, y)` points (non-finite y and, on a log axis, y <= 0 are skipped; a NaN x ends
    /// one line and starts the next)
    pub points: Vec<(f64, f64)>,
    /// for a band: the lower edge at the same x (the points are the upper edge)
    pub lower: Option<Vec<f64>>,
    /// draw markers at the points
    pub markers: bool,
}

impl Series {
    /// A line.
    pub fn line(name: impl Into<String>, points: Vec<(f64, f64)>) -> Self {
        Self {
            name: name.into(),
            points,
            lower: None,
            markers: false,
        }
    }
    /// A line with markers.
    pub fn marked(name: impl Into<String>, points: Vec<(f64, f64)>) -> Self {
        Self {
            markers: true,
            ..Self::line(name, points)
        }
    }
    /// A shaded band between `lower` and `upper` over `x`.
    pub fn band(name: impl Into<String>, x: &[f64], lower: &[f64], upper: &[f64]) -> Self {
        Self {
            name: name.into(),
            points: x.iter().copied().zip(upper.iter().copied()).collect(),
            lower: Some(lower.to_vec()),
            markers: false,
        }
    }
}

/// One chart of a figure.
#[derive(Debug, Clone, Serialize)]
pub struct Panel {
    /// caption
    pub title: String,
    /// x-axis label
    pub x_label: String,
    /// y-axis label
    pub y_label: String,
    /// logarithmic y axis
    pub log_y: bool,
    /// the curves
    pub series: Vec<Series>,
    /// one unit on the x axis as long as one on the y axis (a path in the plane: a circle
    /// drawn round); the shorter range is widened about its centre
    pub equal_aspect: bool,
}

impl Panel {
    /// An empty panel.
    pub fn new(title: impl Into<String>, x_label: &str, y_label: &str, log_y: bool) -> Self {
        Self {
            title: title.into(),
            x_label: x_label.into(),
            y_label: y_label.into(),
            log_y,
            series: Vec::new(),
            equal_aspect: false,
        }
    }
    /// The same units on both axes (see [`Panel::equal_aspect`]).
    pub fn with_equal_aspect(mut self) -> Self {
        self.equal_aspect = true;
        self
    }
    /// Adds a curve.
    pub fn with(mut self, s: Series) -> Self {
        self.series.push(s);
        self
    }
    /// Marks a value the paper states for this figure: a vertical line at `x` over the y
    /// range of the curves added so far, labelled `paper: {what}` (call after the data).
    pub fn with_paper_mark(self, what: &str, x: f64) -> Self {
        let ok = |y: &f64| y.is_finite() && (!self.log_y || *y > 0.0);
        let ys: Vec<f64> = self
            .series
            .iter()
            .flat_map(|s| s.points.iter().map(|p| p.1))
            .filter(ok)
            .collect();
        let lo = ys.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = ys.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        if !(lo.is_finite() && hi.is_finite()) {
            return self;
        }
        self.with(Series::line(
            format!("paper: {what}"),
            vec![(x, lo), (x, hi)],
        ))
    }
}

/// A figure: panels on a grid of `cols` columns.
#[derive(Debug, Clone, Serialize)]
pub struct Figure {
    /// file name stem suffix (empty for the item's only figure)
    pub suffix: String,
    /// the panels
    pub panels: Vec<Panel>,
    /// grid columns
    pub cols: usize,
}

static FONT: Once = Once::new();

fn register_font() {
    FONT.call_once(|| {
        let bytes: &'static [u8] = include_bytes!("../assets/DejaVuSans.ttf");
        // the bundled font is valid; a failure would only lose the text of PNGs
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, bytes);
    });
}

const COLORS: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(23, 190, 207),
];

fn err<E: std::fmt::Debug>(e: E) -> ReportError {
    ReportError::Plot(format!("{e:?}"))
}

/// A compact tick label: `1e-6`, `250`, `0.25`.
fn tick(v: f64) -> String {
    let a = v.abs();
    if a == 0.0 {
        "0".into()
    } else if !(1e-3..1e5).contains(&a) {
        let e = a.log10().floor();
        let m = v / 10f64.powf(e);
        if (m.abs() - 1.0).abs() < 1e-9 {
            format!("{}1e{}", if v < 0.0 { "-" } else { "" }, e as i32)
        } else {
            format!("{m:.1}e{}", e as i32)
        }
    } else {
        let s = format!("{v:.3}");
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    }
}

fn ranges(p: &Panel) -> Ranges {
    let (mut x0, mut x1, mut y0, mut y1) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    let ok = |y: f64| y.is_finite() && (!p.log_y || y > 0.0);
    for s in &p.series {
        let lows = s.lower.iter().flatten().copied();
        for (x, y) in s
            .points
            .iter()
            .copied()
            .chain(s.points.iter().map(|p| p.0).zip(lows))
        {
            if x.is_finite() && ok(y) {
                x0 = x0.min(x);
                x1 = x1.max(x);
                y0 = y0.min(y);
                y1 = y1.max(y);
            }
        }
    }
    if !x0.is_finite() {
        return ((0.0, 1.0), if p.log_y { (0.1, 1.0) } else { (0.0, 1.0) });
    }
    if x1 <= x0 {
        x1 = x0 + 1.0;
    }
    if p.log_y {
        if y1 <= y0 {
            y1 = y0 * 10.0;
        }
        // whole decades: every decade of the data has its label, the lowest and highest too
        (
            (x0, x1),
            (
                10f64.powf(y0.log10().floor()),
                10f64.powf(y1.log10().ceil()),
            ),
        )
    } else {
        let pad = if y1 > y0 {
            0.05 * (y1 - y0)
        } else {
            y0.abs().max(1.0) * 0.1
        };
        ((x0, x1), (y0 - pad, y1 + pad))
    }
}

/// `ranges` widened so that a unit spans as many pixels on x as on y in a chart of
/// `(width, height)` pixels (less its label areas, margins and caption, as `draw_panel!`
/// lays them out).
fn equal_aspect(((x0, x1), (y0, y1)): Ranges, (width, height): (u32, u32)) -> Ranges {
    let plot_w = (f64::from(width) - 70.0 - 24.0).max(1.0);
    let plot_h = (f64::from(height) - 38.0 - 24.0 - 30.0).max(1.0);
    let (dx, dy) = (x1 - x0, y1 - y0);
    if dx / plot_w > dy / plot_h {
        let (c, half) = (0.5 * (y0 + y1), 0.5 * dx * plot_h / plot_w);
        ((x0, x1), (c - half, c + half))
    } else {
        let (c, half) = (0.5 * (x0 + x1), 0.5 * dy * plot_w / plot_h);
        ((c - half, c + half), (y0, y1))
    }
}

/// The x and y ranges of a panel.
type Ranges = ((f64, f64), (f64, f64));

macro_rules! draw_panel {
    ($area:expr, $legend:expr, $panel:expr, $ranges:expr, $ycoord:expr, $pieces:expr) => {{
        let p: &Panel = $panel;
        let ((x0, x1), (y0, y1)) = $ranges;
        // a tick at zero on a linear axis comes out as rounding noise (-1.1e-16)
        let (xspan, yspan) = (x1 - x0, if p.log_y { 0.0 } else { y1 - y0 });
        let x_tick = move |v: &f64| tick(if v.abs() < 1e-9 * xspan { 0.0 } else { *v });
        let y_tick = move |v: &f64| tick(if v.abs() < 1e-9 * yspan { 0.0 } else { *v });
        let mut chart = ChartBuilder::on($area)
            .caption(&p.title, ("sans-serif", 18))
            .margin(12)
            .x_label_area_size(38)
            .y_label_area_size(70)
            .build_cartesian_2d(x0..x1, $ycoord)
            .map_err(err)?;
        // a log axis gets a label at every decade (plotters thins them out beyond its
        // default of 10 labels)
        let y_labels = if p.log_y {
            ((y1.log10() - y0.log10()).ceil() as usize + 2).max(3)
        } else {
            10
        };
        chart
            .configure_mesh()
            .y_labels(y_labels)
            .x_label_formatter(&x_tick)
            .y_label_formatter(&y_tick)
            .x_desc(p.x_label.as_str())
            .y_desc(p.y_label.as_str())
            .label_style(("sans-serif", 13))
            .draw()
            .map_err(err)?;
        let ok = |y: f64| y.is_finite() && (!p.log_y || y > 0.0);
        for (k, s) in p.series.iter().enumerate() {
            let c = COLORS[k % COLORS.len()];
            if let Some(lower) = &s.lower {
                let mut poly: Vec<(f64, f64)> =
                    s.points.iter().copied().filter(|q| ok(q.1)).collect();
                poly.extend(
                    s.points
                        .iter()
                        .zip(lower)
                        .rev()
                        .filter(|(_, l)| ok(**l))
                        .map(|(q, l)| (q.0, *l)),
                );
                chart
                    .draw_series(std::iter::once(Polygon::new(poly, c.mix(0.25).filled())))
                    .map_err(err)?
                    .label(s.name.as_str())
                    .legend(move |(x, y)| {
                        Rectangle::new([(x, y - 5), (x + 20, y + 5)], c.mix(0.25).filled())
                    });
                continue;
            }
            let pts: Vec<(f64, f64)> = s
                .points
                .iter()
                .copied()
                .filter(|q| q.0.is_finite() && ok(q.1))
                .collect();
            // a point with a NaN x breaks the line (e.g. two limit lines as one series)
            let segments = s.points.split(|q| q.0.is_nan()).map(|seg| {
                seg.iter()
                    .copied()
                    .filter(|q| q.0.is_finite() && ok(q.1))
                    .collect::<Vec<_>>()
            });
            for seg in segments {
                if $pieces {
                    // the raster backend strokes a wide polyline with mitred joins, and a
                    // sharp turn (Q_uu's sign changes in fig:Quu_pd) spiked out of the panel:
                    // one piece per segment has no joins
                    for w in seg.windows(2) {
                        let piece = LineSeries::new(w.iter().copied(), c.stroke_width(2));
                        chart.draw_series(piece).map_err(err)?;
                    }
                } else {
                    chart
                        .draw_series(LineSeries::new(seg, c.stroke_width(2)))
                        .map_err(err)?;
                }
            }
            // the marker's shape changes with the series (dot, ring, cross), so that a
            // curve under another one (fig:feedback_comp's DDP and iLQR) stays visible
            if s.markers {
                match k % 3 {
                    0 => chart
                        .draw_series(pts.iter().map(|q| Circle::new(*q, 3, c.filled())))
                        .map_err(err)?,
                    1 => chart
                        .draw_series(pts.iter().map(|q| Circle::new(*q, 6, c.stroke_width(2))))
                        .map_err(err)?,
                    _ => chart
                        .draw_series(pts.iter().map(|q| Cross::new(*q, 5, c.stroke_width(2))))
                        .map_err(err)?,
                };
            }
        }
        // the legend beside the chart, in its own strip: it never hides a curve
        let legend = $legend;
        for (k, sr) in p.series.iter().enumerate() {
            let c = COLORS[k % COLORS.len()];
            let y = 40 + 20 * k as i32;
            if sr.lower.is_some() {
                legend
                    .draw(&Rectangle::new(
                        [(4, y - 5), (24, y + 5)],
                        c.mix(0.25).filled(),
                    ))
                    .map_err(err)?;
            } else {
                legend
                    .draw(&PathElement::new(vec![(4, y), (24, y)], c.stroke_width(2)))
                    .map_err(err)?;
                if sr.markers {
                    let at = (14, y);
                    match k % 3 {
                        0 => legend.draw(&Circle::new(at, 3, c.filled())),
                        1 => legend.draw(&Circle::new(at, 6, c.stroke_width(2))),
                        _ => legend.draw(&Cross::new(at, 5, c.stroke_width(2))),
                    }
                    .map_err(err)?;
                }
            }
            legend
                .draw(&Text::new(
                    sr.name.clone(),
                    (30, y - 7),
                    ("sans-serif", 13).into_font(),
                ))
                .map_err(err)?;
        }
    }};
}

/// Draws `fig` on `root`; `pieces`: each line segment on its own (the raster backend, whose
/// wide polylines spike at sharp turns).
fn draw<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    fig: &Figure,
    pieces: bool,
) -> Result<(), ReportError>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(err)?;
    let rows = fig.panels.len().div_ceil(fig.cols);
    let areas = root.split_evenly((rows, fig.cols));
    for (area, panel) in areas.iter().zip(&fig.panels) {
        // data within one decade: a log axis would have one label or none, so linear
        let linear;
        let panel = if panel.log_y && {
            let ys = panel
                .series
                .iter()
                .flat_map(|s| s.points.iter().map(|q| q.1))
                .filter(|y| y.is_finite() && *y > 0.0);
            let (lo, hi) = ys.fold((f64::INFINITY, 0.0f64), |(a, b), y| (a.min(y), b.max(y)));
            hi / lo < 10.0
        } {
            linear = Panel {
                log_y: false,
                ..panel.clone()
            };
            &linear
        } else {
            panel
        };
        // the chart and, at its right, the legend's strip
        let (width, height) = area.dim_in_pixel();
        let (chart_area, legend_area) = area.split_horizontally(width - LEGEND_WIDTH);
        let r = match panel.equal_aspect && !panel.log_y {
            true => equal_aspect(ranges(panel), (width - LEGEND_WIDTH, height)),
            false => ranges(panel),
        };
        let (y0, y1) = r.1;
        if panel.log_y {
            draw_panel!(
                &chart_area,
                &legend_area,
                panel,
                r,
                (y0..y1).log_scale(),
                pieces
            );
        } else {
            draw_panel!(&chart_area, &legend_area, panel, r, y0..y1, pieces);
        }
    }
    root.present().map_err(err)?;
    Ok(())
}

/// Pixel size of a figure.
pub fn size(fig: &Figure) -> (u32, u32) {
    let rows = fig.panels.len().div_ceil(fig.cols) as u32;
    ((560 + LEGEND_WIDTH) * fig.cols as u32, 400 * rows)
}

/// Pixels of the legend strip at the right of each panel.
const LEGEND_WIDTH: u32 = 200;

/// The figure as an SVG document.
pub fn to_svg(fig: &Figure) -> Result<String, ReportError> {
    register_font();
    let mut s = String::new();
    {
        let root = SVGBackend::with_string(&mut s, size(fig)).into_drawing_area();
        draw(root, fig, false)?;
    }
    Ok(s)
}

/// The figure as a PNG file at `path` (which must end in `.png`).
pub fn to_png(fig: &Figure, path: &std::path::Path) -> Result<(), ReportError> {
    register_font();
    let root = BitMapBackend::new(path, size(fig)).into_drawing_area();
    draw(root, fig, true)
}
