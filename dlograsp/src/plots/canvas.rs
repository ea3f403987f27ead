//! What both figures share: the palette, sizes scaled to the image, the frame (axes, y ticks,
//! group separators), the box glyph, and rendering into an RGB buffer written as PNG.
//!
//! Shapes are drawn by plotters' bitmap backend into an RGB buffer, which is encoded as PNG with
//! the `image` crate (plotters' own `bitmap_encoder` would pull in a second, older `image`).

use std::fmt::Display;
use std::path::Path;

use image::ImageEncoder;
use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, VPos};

use super::stats::BoxStats;
use super::text::{face, register_plotters_font, Rotation, TextLayer};
use super::{PlotError, MAX_SIZE_PX, MIN_SIZE_PX};

/// Configuration colours, by box index within a group (Tableau 10, as matplotlib's default cycle).
const PALETTE: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

/// How far the box fill is blended towards white (0 = full colour, 1 = white).
const FILL_TINT: f64 = 0.6;
/// Colour of the dashed reference line and its label.
pub(super) const REFERENCE_COLOR: RGBColor = RGBColor(200, 0, 0);
const GRID_COLOR: RGBColor = RGBColor(225, 225, 225);
const SEPARATOR_COLOR: RGBColor = RGBColor(200, 200, 200);
pub(super) const TEXT_COLOR: RGBColor = RGBColor(0, 0, 0);
pub(super) const SUBTLE_TEXT_COLOR: RGBColor = RGBColor(90, 90, 90);

/// Outline (stroke) colour of box `index` within a group.
pub(super) fn box_color(index: usize) -> RGBColor {
    PALETTE[index % PALETTE.len()]
}

/// Fill colour of box `index` within a group: [`box_color`] blended towards white.
pub(super) fn box_fill_color(index: usize) -> RGBColor {
    let RGBColor(r, g, b) = box_color(index);
    let mix = |c: u8| -> u8 {
        let c = f64::from(c);
        (c + (255.0 - c) * FILL_TINT).round().clamp(0.0, 255.0) as u8
    };
    RGBColor(mix(r), mix(g), mix(b))
}

pub(super) type Root<'b> = DrawingArea<BitMapBackend<'b>, Shift>;
pub(super) type Chart<'b, 'c> =
    ChartContext<'c, BitMapBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

fn check_size(path: &Path, (width, height): (u32, u32)) -> Result<(), PlotError> {
    let ok = |v: u32| (MIN_SIZE_PX..=MAX_SIZE_PX).contains(&v);
    if ok(width) && ok(height) {
        Ok(())
    } else {
        Err(PlotError::InvalidSize {
            path: path.to_path_buf(),
            width,
            height,
        })
    }
}

/// Font sizes and line widths, scaled to the image (1.0 at 1200×700).
#[derive(Debug, Clone, Copy)]
pub(super) struct Metrics {
    scale: f64,
}

impl Metrics {
    pub(super) fn new((w, h): (u32, u32)) -> Self {
        let scale = (f64::from(w) / 1200.0).min(f64::from(h) / 700.0);
        Self {
            scale: scale.clamp(0.45, 6.0),
        }
    }
    pub(super) fn px(&self, base: f64) -> f64 {
        base * self.scale
    }
    pub(super) fn ipx(&self, base: f64) -> i32 {
        self.px(base).round() as i32
    }
    pub(super) fn upx(&self, base: f64) -> u32 {
        self.px(base).round().max(1.0) as u32
    }
    pub(super) fn title(&self) -> f64 {
        self.px(28.0)
    }
    pub(super) fn axis_label(&self) -> f64 {
        self.px(21.0)
    }
    pub(super) fn tick(&self) -> f64 {
        self.px(18.0)
    }
    pub(super) fn group(&self) -> f64 {
        self.px(19.0)
    }
    pub(super) fn legend(&self) -> f64 {
        self.px(19.0)
    }
    pub(super) fn small(&self) -> f64 {
        self.px(15.5)
    }
}

/// Ticks at a "nice" step (1, 2, 2.5 or 5 × 10^k) covering `[lo, hi]` with about `target`
/// intervals, and the decimals needed to print them.
pub(super) fn nice_ticks(lo: f64, hi: f64, target: usize) -> (Vec<f64>, usize) {
    let span = hi - lo;
    if !(span.is_finite() && span > 0.0) {
        return (vec![lo], 0);
    }
    let raw = span / target.max(1) as f64;
    let mag = 10f64.powf(raw.log10().floor());
    let norm = raw / mag;
    let mult = [1.0, 2.0, 2.5, 5.0, 10.0]
        .into_iter()
        .find(|&m| norm <= m * (1.0 + 1e-9))
        .unwrap_or(10.0);
    let step = mult * mag;
    let decimals = (0..=9)
        .find(|&d| {
            let s = step * 10f64.powi(d);
            (s - s.round()).abs() < 1e-6 * s.max(1.0)
        })
        .unwrap_or(9) as usize;
    let first = (lo / step - 1e-9).ceil() as i64;
    let last = (hi / step + 1e-9).floor() as i64;
    let ticks = (first..=last).map(|k| k as f64 * step).collect();
    (ticks, decimals)
}

/// Tick label with `decimals` decimals and a typographic minus sign ("−5", never "-0").
pub(super) fn format_tick(v: f64, decimals: usize) -> String {
    let s = format!("{v:.decimals$}");
    match s.strip_prefix('-') {
        Some(rest) if rest.chars().all(|c| c == '0' || c == '.') => rest.to_string(),
        Some(rest) => format!("\u{2212}{rest}"),
        None => s,
    }
}

/// Queues the title centred in the top band; returns the band height.
pub(super) fn draw_title(text: &mut TextLayer, m: &Metrics, width: u32, title: &str) -> i32 {
    if title.is_empty() {
        return m.ipx(12.0);
    }
    let band = m.ipx(28.0 * 1.8);
    text.push(
        title,
        m.title(),
        TEXT_COLOR,
        ((width / 2) as i32, band / 2),
        (HPos::Center, VPos::Center),
    );
    band
}

/// Geometry of box `j` of `k` in group `g`: (centre, half width) in x data units, where group
/// `g` spans `[g, g + 1]`.
pub(super) fn box_slot(g: usize, j: usize, k: usize) -> (f64, f64) {
    let k = k.max(1) as f64;
    let slot = 0.84 / k;
    let centre = g as f64 + 0.08 + (j as f64 + 0.5) * slot;
    let half = (slot * 0.36).min(0.18);
    (centre, half)
}

/// Draws one box (whiskers, caps, box, median, outliers) at x = `centre` in data units; `map`
/// turns a value into the y data coordinate (identity, or log10 for the latency plot).
pub(super) fn draw_box(
    chart: &mut Chart<'_, '_>,
    m: &Metrics,
    stats: &BoxStats,
    (centre, half): (f64, f64),
    index: usize,
    map: &dyn Fn(f64) -> f64,
) -> Result<(), String> {
    let color = box_color(index);
    let line = color.stroke_width(m.upx(2.0));
    let (q1, med, q3) = (map(stats.q1), map(stats.median), map(stats.q3));
    let (wlo, whi) = (map(stats.whisker_lo), map(stats.whisker_hi));
    let cap = half * 0.5;
    let e = |e: DrawingAreaErrorKind<_>| e.to_string();
    chart
        .draw_series([
            PathElement::new(vec![(centre, wlo), (centre, q1)], line),
            PathElement::new(vec![(centre, q3), (centre, whi)], line),
            PathElement::new(vec![(centre - cap, wlo), (centre + cap, wlo)], line),
            PathElement::new(vec![(centre - cap, whi), (centre + cap, whi)], line),
        ])
        .map_err(e)?;
    let corners = [(centre - half, q1), (centre + half, q3)];
    chart
        .draw_series([Rectangle::new(corners, box_fill_color(index).filled())])
        .map_err(e)?;
    chart
        .draw_series([Rectangle::new(corners, line)])
        .map_err(e)?;
    chart
        .draw_series([PathElement::new(
            vec![(centre - half, med), (centre + half, med)],
            TEXT_COLOR.stroke_width(m.upx(3.0)),
        )])
        .map_err(e)?;
    let radius = m.upx(3.5);
    let ring = color.stroke_width(m.upx(1.5));
    chart
        .draw_series(
            stats
                .outliers
                .iter()
                .map(|&v| Circle::new((centre, map(v)), radius, ring)),
        )
        .map_err(e)?;
    Ok(())
}

/// Pixel rectangle of the plotting area: (left, top, right, bottom).
pub(super) fn plot_rect(chart: &Chart<'_, '_>) -> (i32, i32, i32, i32) {
    let x = chart.x_range();
    let y = chart.y_range();
    let (l, b) = chart.backend_coord(&(x.start, y.start));
    let (r, t) = chart.backend_coord(&(x.end, y.end));
    (l, t, r, b)
}

/// Horizontal grid lines at `ticks` (data y), tick marks and their labels left of the axis.
pub(super) fn draw_y_ticks(
    chart: &mut Chart<'_, '_>,
    root: &Root<'_>,
    text: &mut TextLayer,
    m: &Metrics,
    ticks: &[(f64, String)],
) -> Result<(), String> {
    let x = chart.x_range();
    chart
        .draw_series(ticks.iter().map(|(y, _)| {
            PathElement::new(vec![(x.start, *y), (x.end, *y)], GRID_COLOR.stroke_width(1))
        }))
        .map_err(|e| e.to_string())?;
    let (left, ..) = plot_rect(chart);
    for (y, label) in ticks {
        let (_, py) = chart.backend_coord(&(x.start, *y));
        root.draw(&PathElement::new(
            vec![(left - m.ipx(6.0), py), (left, py)],
            TEXT_COLOR.stroke_width(m.upx(1.0)),
        ))
        .map_err(|e| e.to_string())?;
        text.push(
            label,
            m.tick(),
            TEXT_COLOR,
            (left - m.ipx(10.0), py),
            (HPos::Right, VPos::Center),
        );
    }
    Ok(())
}

/// Axis lines (left and bottom) only; all labels are drawn by [`TextLayer`].
pub(super) fn draw_axes(chart: &mut Chart<'_, '_>, m: &Metrics) -> Result<(), String> {
    chart
        .configure_mesh()
        .disable_mesh()
        .x_labels(0)
        .y_labels(0)
        .axis_style(TEXT_COLOR.stroke_width(m.upx(1.0)))
        .draw()
        .map_err(|e| e.to_string())
}

/// Vertical separators between groups `0..n` (at x = 1 .. n−1).
pub(super) fn draw_separators(
    chart: &mut Chart<'_, '_>,
    m: &Metrics,
    n: usize,
) -> Result<(), String> {
    let y = chart.y_range();
    chart
        .draw_series((1..n).map(|g| {
            PathElement::new(
                vec![(g as f64, y.start), (g as f64, y.end)],
                SEPARATOR_COLOR.stroke_width(m.upx(1.0)),
            )
        }))
        .map_err(|e| e.to_string())?;
    Ok(())
}

/// Queues "no data" in the middle of the plot.
pub(super) fn draw_no_data(text: &mut TextLayer, m: &Metrics, chart: &Chart<'_, '_>) {
    let (l, t, r, b) = plot_rect(chart);
    text.push(
        "no data",
        m.axis_label(),
        SUBTLE_TEXT_COLOR,
        ((l + r) / 2, (t + b) / 2),
        (HPos::Center, VPos::Center),
    );
}

/// Encodes the RGB buffer as PNG and writes it to `path`.
fn write_png(path: &Path, rgb: &[u8], (w, h): (u32, u32)) -> Result<(), PlotError> {
    let mut png = Vec::new();
    image::codecs::png::PngEncoder::new(&mut png)
        .write_image(rgb, w, h, image::ExtendedColorType::Rgb8)
        .map_err(|error| PlotError::Encode {
            path: path.to_path_buf(),
            error,
        })?;
    std::fs::write(path, &png).map_err(|error| PlotError::Io {
        path: path.to_path_buf(),
        error,
    })
}

fn draw_error(path: &Path, message: impl Display) -> PlotError {
    PlotError::Draw {
        path: path.to_path_buf(),
        message: message.to_string(),
    }
}

/// Renders with `draw` (shapes through plotters, text queued on the [`TextLayer`]) into a white
/// RGB buffer of `size`, blends the text on top and writes the result to `path` as PNG.
pub(super) fn render_png(
    path: &Path,
    size: (u32, u32),
    draw: impl FnOnce(&Root<'_>, &mut TextLayer) -> Result<(), String>,
) -> Result<(), PlotError> {
    check_size(path, size)?;
    register_plotters_font()?;
    let mut text = TextLayer::new(face()?);
    let mut rgb = vec![255u8; size.0 as usize * size.1 as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, size).into_drawing_area();
        root.fill(&WHITE).map_err(|e| draw_error(path, e))?;
        draw(&root, &mut text).map_err(|e| draw_error(path, e))?;
        root.present().map_err(|e| draw_error(path, e))?;
    }
    text.blit(&mut rgb, size);
    write_png(path, &rgb, size)
}

/// Layout shared by both plots: space left of the plot for tick labels and the rotated axis
/// description, and the chart built below `top` with `bottom` pixels reserved under it.
pub(super) struct Frame {
    top: i32,
    y_area: i32,
    margin_left: i32,
    margin_right: i32,
}

impl Frame {
    pub(super) fn new(text: &TextLayer, m: &Metrics, top: i32, tick_labels: &[String]) -> Self {
        let widest = tick_labels
            .iter()
            .map(|l| text.width(l, m.tick()).ceil() as i32)
            .max()
            .unwrap_or(0);
        let label_h = text.height(m.axis_label()).ceil() as i32;
        Self {
            top,
            y_area: label_h + m.ipx(14.0) + widest + m.ipx(12.0),
            margin_left: m.ipx(10.0),
            margin_right: m.ipx(24.0),
        }
    }

    pub(super) fn plot_width(&self, width: u32) -> f64 {
        f64::from((width as i32 - self.y_area - self.margin_left - self.margin_right).max(1))
    }

    pub(super) fn build<'c, 'b>(
        &self,
        root: &'c Root<'b>,
        m: &Metrics,
        bottom: i32,
        x: std::ops::Range<f64>,
        y: std::ops::Range<f64>,
    ) -> Result<Chart<'b, 'c>, String>
    where
        'b: 'c,
    {
        // Built on the whole image with the title/legend band as top margin, so that the chart
        // borrows `root` and can be returned.
        ChartBuilder::on(root)
            .margin_left(self.margin_left)
            .margin_right(self.margin_right)
            .margin_top(self.top + m.ipx(6.0))
            .margin_bottom(m.ipx(4.0))
            .x_label_area_size(bottom)
            .y_label_area_size(self.y_area)
            .build_cartesian_2d(x, y)
            .map_err(|e| e.to_string())
    }

    /// Queues the y axis description, rotated, centred on the plot's height.
    pub(super) fn y_desc(
        &self,
        text: &mut TextLayer,
        m: &Metrics,
        chart: &Chart<'_, '_>,
        desc: &str,
    ) {
        let (_, top, _, bottom) = plot_rect(chart);
        text.push_rotated(
            desc,
            m.axis_label(),
            TEXT_COLOR,
            (self.margin_left, (top + bottom) / 2),
            (HPos::Left, VPos::Center),
            Rotation::Ccw90,
        );
    }
}

#[cfg(test)]
mod tests {
    use super::super::test_util::close;
    use super::*;

    #[test]
    fn nice_ticks_known_answers() {
        // raw step 8.64 → 10
        let (t, d) = nice_ticks(0.0, 86.4, 10);
        assert_eq!(t, [0.0, 10.0, 20.0, 30.0, 40.0, 50.0, 60.0, 70.0, 80.0]);
        assert_eq!(d, 0);
        // raw step 0.648 → 1, symmetric, includes 0
        let (t, d) = nice_ticks(-3.24, 3.24, 10);
        assert_eq!(t.len(), 7);
        assert!(close(t[0], -3.0) && close(t[6], 3.0) && t[3].abs() < 1e-12);
        assert_eq!(d, 0);
        // raw step 2.5 → 2.5, needs one decimal
        let (t, d) = nice_ticks(0.0, 25.0, 10);
        assert_eq!(t.len(), 11);
        assert!(close(t[1], 2.5) && close(t[10], 25.0));
        assert_eq!(d, 1);
        // raw step 0.125 → 0.2
        let (t, d) = nice_ticks(0.0, 1.0, 8);
        assert_eq!(t.len(), 6);
        assert!(close(t[5], 1.0));
        assert_eq!(d, 1);
        assert_eq!(nice_ticks(3.0, 3.0, 10), (vec![3.0], 0));
    }

    #[test]
    fn tick_formatting() {
        assert_eq!(format_tick(-0.0001, 1), "0.0");
        assert_eq!(format_tick(-2.5, 1), "\u{2212}2.5");
        assert_eq!(format_tick(20.0, 0), "20");
    }
}
