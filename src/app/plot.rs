//! Figures as PNG and SVG (plotters, with DejaVu Sans embedded so that text renders on a
//! machine without system fonts).
//!
//! A [`Figure`] is a grid of [`Panel`]s, each a set of [`Series`] with axis labels; the same
//! description is drawn once to PNG and once to SVG.

use std::path::Path;
use std::sync::Once;

use anyhow::{anyhow, Context};
use plotters::coord::Shift;
use plotters::prelude::*;

/// DejaVu Sans (Bitstream Vera licence, see `assets/fonts/DejaVu-LICENSE.txt`).
const FONT: &[u8] = include_bytes!("../../assets/fonts/DejaVuSans.ttf");
const FAMILY: &str = "sans-serif";

static REGISTER_FONT: Once = Once::new();

pub(crate) fn register_font() {
    REGISTER_FONT.call_once(|| {
        // The embedded font is valid by construction; a failure here would only lose text.
        let _ = plotters::style::register_font(FAMILY, FontStyle::Normal, FONT);
    });
}

/// How a series is drawn.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Style {
    /// A solid line.
    Line,
    /// A dashed line (desired values, references).
    Dashed,
    /// Filled dots of the given radius in pixels.
    Points(u32),
    /// A cross marker of the given size with its label drawn beside it (the target, say).
    Marker(u32),
}

/// One series of (x, y) points; non-finite points are skipped.
#[derive(Debug, Clone)]
pub struct Series {
    /// Legend label (empty: no legend entry).
    pub label: String,
    /// The points.
    pub points: Vec<(f64, f64)>,
    /// Colour.
    pub color: RGBColor,
    /// Drawing style.
    pub style: Style,
}

impl Series {
    /// A solid line.
    pub fn line(label: &str, points: Vec<(f64, f64)>, color: RGBColor) -> Self {
        Series {
            label: label.into(),
            points,
            color,
            style: Style::Line,
        }
    }

    /// A dashed line.
    pub fn dashed(label: &str, points: Vec<(f64, f64)>, color: RGBColor) -> Self {
        Series {
            label: label.into(),
            points,
            color,
            style: Style::Dashed,
        }
    }

    /// A labelled marker at one point.
    pub fn marker(label: &str, at: (f64, f64), color: RGBColor) -> Self {
        Series {
            label: label.into(),
            points: vec![at],
            color,
            style: Style::Marker(8),
        }
    }
}

/// One chart of a figure.
#[derive(Debug, Clone, Default)]
pub struct Panel {
    /// Title above the chart.
    pub title: String,
    /// x axis label with unit.
    pub x_label: String,
    /// y axis label with unit.
    pub y_label: String,
    /// The series.
    pub series: Vec<Series>,
    /// Use the same scale on both axes (paths in the plane).
    pub equal_aspect: bool,
    /// Vertical lines across the chart at these x, labelled (T1 and T2 on a time axis, say).
    pub marks: Vec<Mark>,
    /// The x axis spans the data exactly, unpadded (a time axis that ends when the run did).
    pub tight_x: bool,
    /// The y axis spans the bulk of the values (all but the outer 1 % at each end, widened to
    /// take in whatever lies within half that span), not a few spikes: those are cut at the
    /// chart's edge.
    pub robust_y: bool,
}

/// A labelled vertical line of a [`Panel`].
#[derive(Debug, Clone, PartialEq)]
pub struct Mark {
    /// Where, in the x axis' unit.
    pub x: f64,
    /// The label drawn at its top.
    pub label: String,
}

/// A grid of panels.
#[derive(Debug, Clone)]
pub struct Figure {
    /// Title over the whole figure.
    pub title: String,
    /// Grid rows.
    pub rows: usize,
    /// Grid columns.
    pub cols: usize,
    /// Panels, row by row.
    pub panels: Vec<Panel>,
    /// Size in pixels.
    pub size: (u32, u32),
}

/// Seed-figure-like colours.
pub mod colors {
    use plotters::style::RGBColor;
    /// Blue, the measured or actual value.
    pub const BLUE: RGBColor = RGBColor(31, 119, 180);
    /// Red, the desired value.
    pub const RED: RGBColor = RGBColor(214, 39, 40);
    /// Green.
    pub const GREEN: RGBColor = RGBColor(44, 160, 44);
    /// Orange.
    pub const ORANGE: RGBColor = RGBColor(255, 127, 14);
    /// Purple.
    pub const PURPLE: RGBColor = RGBColor(148, 103, 189);
    /// Black.
    pub const BLACK: RGBColor = RGBColor(0, 0, 0);
    /// Grey.
    pub const GREY: RGBColor = RGBColor(127, 127, 127);
}

/// Writes `dir/stem.png` and `dir/stem.svg`.
pub fn save(fig: &Figure, dir: &Path, stem: &str) -> anyhow::Result<()> {
    register_font();
    std::fs::create_dir_all(dir)
        .with_context(|| format!("cannot create output folder '{}'", dir.display()))?;
    let png = dir.join(format!("{stem}.png"));
    {
        let root = BitMapBackend::new(&png, fig.size).into_drawing_area();
        draw(&root, fig).with_context(|| format!("cannot draw '{}'", png.display()))?;
        root.present()
            .map_err(|e| anyhow!("cannot write '{}': {e}", png.display()))?;
    }
    let svg = dir.join(format!("{stem}.svg"));
    {
        let root = SVGBackend::new(&svg, fig.size).into_drawing_area();
        draw(&root, fig).with_context(|| format!("cannot draw '{}'", svg.display()))?;
        root.present()
            .map_err(|e| anyhow!("cannot write '{}': {e}", svg.display()))?;
    }
    Ok(())
}

/// Writes each label (x, y in pixels, the text) onto a picture, white on a dark box, so that it
/// reads on any image.
pub(crate) fn label_picture(canvas: &mut crate::vision::draw::Canvas, labels: &[(i32, i32, &str)]) {
    register_font();
    let (w, h) = canvas.size();
    let root =
        BitMapBackend::with_buffer(canvas.rgb_mut(), (w as u32, h as u32)).into_drawing_area();
    for &(x, y, text) in labels {
        let font = (FAMILY, 18).into_font().color(&WHITE);
        let width = 10 * text.chars().count() as i32 + 12;
        // Drawing into a buffer of the right size cannot fail; a failure would only lose a label.
        let _ = root.draw(&Rectangle::new(
            [(x, y), (x + width, y + 24)],
            BLACK.mix(0.6).filled(),
        ));
        let _ = root.draw(&Text::new(text.to_string(), (x + 6, y + 3), font));
    }
    let _ = root.present();
}

fn draw<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, fig: &Figure) -> anyhow::Result<()> {
    let err = |e: DrawingAreaErrorKind<DB::ErrorType>| anyhow!("{e}");
    root.fill(&WHITE).map_err(err)?;
    let body = root
        .titled(&fig.title, (FAMILY, 22).into_font())
        .map_err(err)?;
    let areas = body.split_evenly((fig.rows, fig.cols));
    for (area, panel) in areas.iter().zip(&fig.panels) {
        draw_panel(area, panel).map_err(err)?;
    }
    Ok(())
}

/// Largest magnitude drawn: a value beyond it (a diverged run's) is left out like a non-finite
/// one, so that every axis has a finite, drawable range.
const PLOT_LIMIT: f64 = 1e12;

/// The points of a line as a chart `columns` pixels wide draws them: for a series whose x never
/// decreases (a time series), per pixel column the first, the lowest, the highest and the last
/// point, in their order (so every peak and the line's shape are kept); any other series (a
/// path) thinned by a regular stride to 4 points a column, its last point kept.
pub fn decimate(points: &[(f64, f64)], x0: f64, x1: f64, columns: usize) -> Vec<(f64, f64)> {
    let columns = columns.max(1);
    if points.len() <= 4 * columns {
        return points.to_vec();
    }
    if !points.windows(2).all(|w| w[1].0 >= w[0].0) || x1 <= x0 {
        let stride = points.len().div_ceil(4 * columns);
        let mut out: Vec<(f64, f64)> = points.iter().copied().step_by(stride).collect();
        let last = points[points.len() - 1];
        if out.last() != Some(&last) {
            out.push(last);
        }
        return out;
    }
    let column = |x: f64| (((x - x0) / (x1 - x0) * columns as f64) as usize).min(columns - 1);
    let mut out = Vec::with_capacity(4 * columns);
    let mut start = 0;
    while start < points.len() {
        let c = column(points[start].0);
        let mut end = start;
        while end < points.len() && column(points[end].0) == c {
            end += 1;
        }
        let bucket = &points[start..end];
        let (mut lo, mut hi) = (0, 0);
        for (i, p) in bucket.iter().enumerate() {
            if p.1 < bucket[lo].1 {
                lo = i;
            }
            if p.1 > bucket[hi].1 {
                hi = i;
            }
        }
        let mut keep = [0, lo.min(hi), lo.max(hi), bucket.len() - 1];
        keep.sort_unstable();
        let mut last = None;
        for i in keep {
            if last != Some(i) {
                out.push(bucket[i]);
                last = Some(i);
            }
        }
        start = end;
    }
    out
}

/// Whether a value can be drawn.
fn plottable(v: f64) -> bool {
    v.is_finite() && v.abs() <= PLOT_LIMIT
}

/// Data range of all plottable points, padded; a flat range is widened so that it can be drawn.
fn range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.filter(|v| plottable(*v)) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return (-1.0, 1.0);
    }
    let span = hi - lo;
    let pad = if span > 1e-12 * (1.0 + hi.abs().max(lo.abs())) {
        0.05 * span
    } else {
        0.5 * (1.0 + lo.abs()) * 0.1
    };
    (lo - pad, hi + pad)
}

/// The range of the plottable values, unpadded; a flat or empty range as [`range`] makes it.
fn tight_range(values: impl Iterator<Item = f64> + Clone) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.clone().filter(|v| plottable(*v)) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if lo < hi {
        (lo, hi)
    } else {
        range(values)
    }
}

/// The share of values a robust axis may leave out at each end.
const ROBUST_TAIL: f64 = 0.01;

/// The range of the values without their outer [`ROBUST_TAIL`] at each end, widened to take in
/// every value within half its span beyond it (so that only isolated spikes are cut), padded as
/// [`range`].
fn robust_range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let mut v: Vec<f64> = values.filter(|v| plottable(*v)).collect();
    if v.len() < 20 {
        return range(v.into_iter());
    }
    v.sort_by(f64::total_cmp);
    let cut = ((v.len() as f64) * ROBUST_TAIL) as usize;
    let (lo, hi) = (v[cut], v[v.len() - 1 - cut]);
    let reach = 0.5 * (hi - lo);
    range(
        v.into_iter()
            .filter(|x| *x >= lo - reach && *x <= hi + reach),
    )
}

/// Where the legend covers the fewest points: of the four corners, the one whose box of
/// `size` (a fraction of the chart's width and height) holds the fewest drawn points, upper
/// right on a tie.
fn legend_corner(
    points: &[(f64, f64)],
    (x0, x1): (f64, f64),
    (y0, y1): (f64, f64),
    size: (f64, f64),
) -> SeriesLabelPosition {
    let (w, h) = ((x1 - x0) * size.0, (y1 - y0) * size.1);
    let corners = [
        (SeriesLabelPosition::UpperRight, x1 - w, y1 - h),
        (SeriesLabelPosition::UpperLeft, x0, y1 - h),
        (SeriesLabelPosition::LowerRight, x1 - w, y0),
        (SeriesLabelPosition::LowerLeft, x0, y0),
    ];
    let covered = |bx: f64, by: f64| {
        points
            .iter()
            .filter(|p| p.0 >= bx && p.0 <= bx + w && p.1 >= by && p.1 <= by + h)
            .count()
    };
    corners
        .into_iter()
        .map(|(pos, bx, by)| (covered(bx, by), pos))
        .min_by_key(|(n, _)| *n)
        .map_or(SeriesLabelPosition::UpperRight, |(_, pos)| pos)
}

fn draw_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    panel: &Panel,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let all = || panel.series.iter().flat_map(|s| s.points.iter());
    let (mut x0, mut x1) = if panel.tight_x {
        tight_range(all().map(|p| p.0))
    } else {
        range(all().map(|p| p.0))
    };
    let (mut y0, mut y1) = if panel.robust_y {
        robust_range(all().map(|p| p.1))
    } else {
        range(all().map(|p| p.1))
    };
    if panel.equal_aspect {
        let (w, h) = area.dim_in_pixel();
        let (w, h) = (f64::from(w.max(1)), f64::from(h.max(1)));
        let scale = ((x1 - x0) / w).max((y1 - y0) / h);
        let (cx, cy) = (0.5 * (x0 + x1), 0.5 * (y0 + y1));
        x0 = cx - 0.5 * scale * w;
        x1 = cx + 0.5 * scale * w;
        y0 = cy - 0.5 * scale * h;
        y1 = cy + 0.5 * scale * h;
    }
    let mut chart = ChartBuilder::on(area)
        .caption(&panel.title, (FAMILY, 16).into_font())
        .margin(8)
        .x_label_area_size(36)
        .y_label_area_size(58)
        .build_cartesian_2d(x0..x1, y0..y1)?;
    chart
        .configure_mesh()
        .x_desc(&panel.x_label)
        .y_desc(&panel.y_label)
        .label_style((FAMILY, 12).into_font())
        .axis_desc_style((FAMILY, 13).into_font())
        .light_line_style(RGBColor(235, 235, 235))
        .draw()?;
    let mut any_label = false;
    let columns = area.dim_in_pixel().0 as usize;
    // Points beyond a robust axis are drawn at its edge (a cut spike), not off the chart.
    let inside = |(x, y): (f64, f64)| (x, y.clamp(y0, y1));
    let mut drawn = Vec::new();
    for s in &panel.series {
        let pts: Vec<(f64, f64)> = s
            .points
            .iter()
            .copied()
            .filter(|p| plottable(p.0) && plottable(p.1))
            .map(inside)
            .collect();
        let pts = match s.style {
            Style::Line | Style::Dashed => decimate(&pts, x0, x1, columns),
            _ => pts,
        };
        drawn.extend_from_slice(&pts);
        let color = s.color;
        let ann = match s.style {
            // Width 1: plotters joins wider polylines with mitres, which spike on noisy zig-zags.
            Style::Line => chart.draw_series(LineSeries::new(pts, color.stroke_width(1)))?,
            Style::Dashed => {
                chart.draw_series(DashedLineSeries::new(pts, 8, 5, color.stroke_width(2)))?
            }
            Style::Points(r) => chart.draw_series(
                pts.into_iter()
                    .map(move |p| Circle::new(p, r, color.filled())),
            )?,
            Style::Marker(size) => {
                let label = s.label.clone();
                chart.draw_series(pts.into_iter().map(move |p| {
                    EmptyElement::at(p)
                        + Cross::new((0, 0), size, color.stroke_width(3))
                        + Text::new(label.clone(), (10, -14), (FAMILY, 13).into_font())
                }))?
            }
        };
        if !s.label.is_empty() && !matches!(s.style, Style::Marker(_)) {
            any_label = true;
            ann.label(s.label.clone()).legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2))
            });
        }
    }
    for m in &panel.marks {
        if !(plottable(m.x) && m.x >= x0 && m.x <= x1) {
            continue;
        }
        chart.draw_series(DashedLineSeries::new(
            [(m.x, y0), (m.x, y1)],
            4,
            4,
            colors::GREY.stroke_width(1),
        ))?;
        chart.draw_series(std::iter::once(
            EmptyElement::at((m.x, y1))
                + Text::new(m.label.clone(), (4, 2), (FAMILY, 12).into_font()),
        ))?;
    }
    if any_label {
        // The legend's box, estimated from its entries: 12 px text, a 18 px line sample.
        let entries = panel.series.iter().filter(|s| !s.label.is_empty()).count();
        let widest = panel
            .series
            .iter()
            .map(|s| s.label.chars().count())
            .max()
            .unwrap_or(0);
        let (pw, ph) = chart.plotting_area().dim_in_pixel();
        let size = (
            (40.0 + 7.0 * widest as f64) / f64::from(pw.max(1)),
            (10.0 + 18.0 * entries as f64) / f64::from(ph.max(1)),
        );
        chart
            .configure_series_labels()
            .label_font((FAMILY, 12).into_font())
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK.mix(0.3))
            .position(legend_corner(&drawn, (x0, x1), (y0, y1), size))
            .draw()?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The decimated line keeps every column's extremes (so the global peak and trough), its
    /// first and last points, the order of x, and at most 4 points a column.
    #[test]
    fn decimation_keeps_peaks_and_order() {
        let n = 20_001;
        let mut pts: Vec<(f64, f64)> = (0..n)
            .map(|i| {
                let t = i as f64 * 0.01;
                (t, (t * 3.0).sin() + 0.1 * ((i * 7919) % 13) as f64)
            })
            .collect();
        pts[12_345].1 = 9.5; // a one-sample spike
        pts[777].1 = -4.0;
        let out = decimate(&pts, 0.0, 200.0, 500);
        assert!(out.len() <= 4 * 500, "{}", out.len());
        assert_eq!(out.first(), pts.first());
        assert_eq!(out.last(), pts.last());
        assert!(out.windows(2).all(|w| w[1].0 >= w[0].0));
        let max = out.iter().map(|p| p.1).fold(f64::MIN, f64::max);
        let min = out.iter().map(|p| p.1).fold(f64::MAX, f64::min);
        assert_eq!((max, min), (9.5, -4.0));
        // Per column, the extremes of the original points are there.
        let column = |x: f64| ((x / 200.0 * 500.0) as usize).min(499);
        for c in [0usize, 123, 499] {
            let orig = pts.iter().filter(|p| column(p.0) == c);
            let kept: Vec<_> = out.iter().filter(|p| column(p.0) == c).collect();
            let hi = orig.clone().map(|p| p.1).fold(f64::MIN, f64::max);
            assert!(kept.iter().any(|p| p.1 == hi), "column {c}");
        }
        // A path (x going back and forth) is thinned by stride, its last point kept.
        let path: Vec<(f64, f64)> = (0..10_000)
            .map(|i| (((i as f64) * 0.01).sin(), i as f64))
            .collect();
        let thin = decimate(&path, -1.0, 1.0, 100);
        assert!(thin.len() <= 401 && thin.last() == path.last());
        // Short lines are left alone.
        assert_eq!(decimate(&pts[..100], 0.0, 1.0, 500), pts[..100].to_vec());
    }

    #[test]
    fn robust_range_cuts_isolated_spikes_only() {
        // ψ-like: a slow curve with three one-sample spikes near the end.
        let mut v: Vec<f64> = (0..1000).map(|i| -20.0 + 0.02 * i as f64).collect();
        v.extend([400.0, -350.0, 90.0]);
        let (lo, hi) = robust_range(v.iter().copied());
        assert!(
            lo < -19.9 && lo > -22.0 && hi > -0.1 && hi < 2.0,
            "{lo} {hi}"
        );
        // Without spikes it is the plain range.
        let plain: Vec<f64> = (0..1000).map(|i| i as f64).collect();
        assert_eq!(
            robust_range(plain.iter().copied()),
            range(plain.iter().copied())
        );
        // A real second level (a tenth of the values) is not cut.
        let mut two: Vec<f64> = vec![0.0; 900];
        two.extend(vec![10.0; 100]);
        assert!(robust_range(two.iter().copied()).1 > 10.0);
    }

    #[test]
    fn legend_goes_where_no_points_are() {
        let (xr, yr) = ((0.0, 10.0), (0.0, 10.0));
        // A line rising from the lower left to the upper right: the free corners are the
        // upper left and the lower right.
        let rising: Vec<(f64, f64)> = (0..=100)
            .map(|i| (i as f64 * 0.1, i as f64 * 0.1))
            .collect();
        let pos = legend_corner(&rising, xr, yr, (0.3, 0.2));
        assert!(matches!(pos, SeriesLabelPosition::UpperLeft), "{pos:?}");
        // Data filling the top half: the legend goes below.
        let top: Vec<(f64, f64)> = (0..100)
            .flat_map(|i| (0..10).map(move |j| (i as f64 * 0.1, 5.5 + j as f64 * 0.45)))
            .collect();
        let pos = legend_corner(&top, xr, yr, (0.3, 0.2));
        assert!(matches!(pos, SeriesLabelPosition::LowerRight), "{pos:?}");
    }

    #[test]
    fn tight_ranges_end_at_the_data() {
        assert_eq!(
            tight_range([3.0, 84.15, 0.0, f64::NAN].into_iter()),
            (0.0, 84.15)
        );
        assert_eq!(
            tight_range([2.0, 2.0].into_iter()),
            range([2.0, 2.0].into_iter())
        );
        assert_eq!(tight_range(std::iter::empty()), (-1.0, 1.0));
    }

    #[test]
    fn ranges_are_padded_and_safe() {
        let (lo, hi) = range([1.0, 3.0, f64::NAN].into_iter());
        assert!(lo < 1.0 && hi > 3.0);
        let (lo, hi) = range([2.0, 2.0].into_iter());
        assert!(lo < 2.0 && hi > 2.0);
        assert_eq!(range(std::iter::empty()), (-1.0, 1.0));
        // A diverged run's values do not make an infinite axis.
        let (lo, hi) = range([1.0, 1e308, -1e308, 7e41].into_iter());
        assert!(lo.is_finite() && hi.is_finite() && lo < 1.0 && hi > 1.0);
    }
}
