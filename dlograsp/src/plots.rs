//! PNG figures for the benchmark report: grouped box plots and a latency plot.
//!
//! The box plots follow the layout of the thesis' Figs. 5.5 and 5.6 (Section 5.6): one group of
//! boxes per condition (e.g. "Cable / Black", or the grasp-error components x, y, z and the norm),
//! with one box per configuration inside each group so that configurations can be compared side
//! by side. Box `j` of every group gets colour `j` and the legend entry `j`.
//!
//! # Conventions
//!
//! * **Statistics** ([`box_stats`]): non-finite values (NaN, ±inf) are dropped first. Quartiles
//!   use linear interpolation between order statistics, i.e. the value at position
//!   `p · (n − 1)` of the sorted data (NumPy's default `np.percentile(…, method="linear")`,
//!   [`dlo_core::metrics::quantile`]).
//! * **Whiskers** (Tukey): with `IQR = Q3 − Q1`, the upper whisker ends at the largest value
//!   `≤ Q3 + 1.5 · IQR` and the lower one at the smallest value `≥ Q1 − 1.5 · IQR`, so whiskers
//!   always end on a data point. If no data point lies between the fence and the box edge the
//!   whisker collapses onto the box edge (as in matplotlib). Every value beyond a whisker is an
//!   outlier and drawn as a hollow circle.
//! * **Box**: Q1 to Q3, filled with a light tint of the configuration colour and outlined in the
//!   full colour; the median is a thick black line. `n` (the number of finite values) is printed
//!   under the group: "n=42 each" when all its boxes agree, else under each box when that fits,
//!   else as "n=300/300/0" in box order. A reference line is dashed red and listed in the legend.
//! * **Y axis**: starts at 0 when all values (and the reference line) are non-negative; when any
//!   value is negative the axis is symmetric about 0 and a zero line is drawn, so that signed
//!   errors (grasp error along x/y/z) are read against 0.
//! * **Empty input**: an empty box (no finite value) is drawn as nothing but its `n=0` label;
//!   empty groups, an empty group list and all-NaN data give a valid, labelled, empty figure
//!   ("no data" in the middle when nothing at all can be drawn).
//! * **Latency** ([`latency_png`]): one box per series on a logarithmic (base 10) millisecond
//!   axis, with the same whisker rule, and p50 / p99 / max printed under each box. Values that
//!   are not finite or not `> 0` cannot be placed on a log axis and are ignored.
//! * **Text** uses DejaVu Sans, compiled into the binary (`assets/DejaVuSans.ttf`, Bitstream Vera
//!   licence in `assets/DejaVuSans-LICENSE.txt`), so no system font lookup (fontconfig/freetype)
//!   happens. It is registered with plotters (`register_font`, `ab_glyph` feature) for any text
//!   plotters draws itself, but this module lays out and rasterises its labels with `ab_glyph`
//!   directly and blends them on top of the shapes: plotters 0.3.7 places each glyph with a
//!   vertical offset truncated towards zero, which lifts '.' by a pixel ("1.99" read "1·99").
//!   Font sizes scale with the image size, tuned for 1200×700.
//!
//! Shapes are drawn by plotters' bitmap backend into an RGB buffer, which is encoded as PNG with
//! the `image` crate (plotters' own `bitmap_encoder` would pull in a second, older `image`).
//!
//! ```ignore
//! use dlograsp::plots::{box_plot_png, BoxGroup, BoxPlot, BoxSeries};
//! let groups = vec![BoxGroup {
//!     label: "Cable / Black".into(),
//!     boxes: vec![BoxSeries { label: "baseline".into(), values: vec![12.0, 15.0, 21.0] }],
//! }];
//! let plot = BoxPlot {
//!     title: "Reconstruction error",
//!     y_label: "error [mm]",
//!     groups: &groups,
//!     legend: &["baseline"],
//!     reference_line: Some((20.0, "target 20 mm")),
//! };
//! box_plot_png(std::path::Path::new("recon.png"), &plot, (1200, 700))?;
//! # Ok::<(), dlograsp::plots::PlotError>(())
//! ```

use std::fmt::Display;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use ab_glyph::{point, Font, FontRef, GlyphId, PxScale, ScaleFont};
use dlo_core::metrics::quantile;
use image::ImageEncoder;
use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::element::DashedPathElement;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, VPos};

/// DejaVu Sans 2.37, see `assets/DejaVuSans-LICENSE.txt`.
static FONT_TTF: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");

/// Family name under which the embedded font is registered. plotters' own defaults (mesh labels)
/// ask for "sans-serif", so registering under that name covers every text we draw.
const FONT_FAMILY: &str = "sans-serif";

/// Smallest accepted image side in pixels; below this the layout has no room for a plot.
pub const MIN_SIZE_PX: u32 = 200;
/// Largest accepted image side in pixels (a 16384² RGB buffer is 768 MiB).
pub const MAX_SIZE_PX: u32 = 16384;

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
const REFERENCE_COLOR: RGBColor = RGBColor(200, 0, 0);
const GRID_COLOR: RGBColor = RGBColor(225, 225, 225);
const SEPARATOR_COLOR: RGBColor = RGBColor(200, 200, 200);
const TEXT_COLOR: RGBColor = RGBColor(0, 0, 0);
const SUBTLE_TEXT_COLOR: RGBColor = RGBColor(90, 90, 90);

/// Outline (stroke) colour of box `index` within a group.
fn box_color(index: usize) -> RGBColor {
    PALETTE[index % PALETTE.len()]
}

/// Fill colour of box `index` within a group: [`box_color`] blended towards white.
fn box_fill_color(index: usize) -> RGBColor {
    let RGBColor(r, g, b) = box_color(index);
    let mix = |c: u8| -> u8 {
        let c = f64::from(c);
        (c + (255.0 - c) * FILL_TINT).round().clamp(0.0, 255.0) as u8
    };
    RGBColor(mix(r), mix(g), mix(b))
}

/// One box: a label and its raw values (NaN/inf ignored).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct BoxSeries {
    /// Name of this box; used in the legend when [`BoxPlot::legend`] has no entry for its index.
    pub label: String,
    /// Raw values, in the unit of the y axis. Non-finite values are ignored.
    pub values: Vec<f64>,
}

/// A group of boxes drawn side by side at one x position (e.g. one condition "Cable / Black"),
/// one per configuration.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct BoxGroup {
    /// Text under the x axis for this group; wrapped onto several lines when it is too wide.
    pub label: String,
    /// The boxes, one per configuration, in legend order.
    pub boxes: Vec<BoxSeries>,
}

/// A grouped box plot (thesis Figs. 5.5 / 5.6 layout).
#[derive(Debug, Clone, Copy)]
pub struct BoxPlot<'a> {
    /// Title at the top of the figure (empty: no title row).
    pub title: &'a str,
    /// Y axis description, with its unit, e.g. `"reconstruction error [mm]"`.
    pub y_label: &'a str,
    /// The groups, left to right.
    pub groups: &'a [BoxGroup],
    /// Names of the boxes within a group, same order, colour per index. Missing entries fall back
    /// to the first non-empty [`BoxSeries::label`] at that index.
    pub legend: &'a [&'a str],
    /// A horizontal reference (e.g. a target), drawn dashed across the plot with its label.
    pub reference_line: Option<(f64, &'a str)>,
}

/// Five-number summary plus Tukey whiskers of one box (see the module docs for the rules).
#[derive(Debug, Clone, PartialEq)]
pub struct BoxStats {
    /// Smallest finite value (an outlier if below `whisker_lo`).
    pub min: f64,
    /// First quartile (25th percentile, linear interpolation).
    pub q1: f64,
    /// Median (50th percentile, linear interpolation).
    pub median: f64,
    /// Third quartile (75th percentile, linear interpolation).
    pub q3: f64,
    /// Largest finite value (an outlier if above `whisker_hi`).
    pub max: f64,
    /// Lower whisker end: smallest value `≥ q1 − 1.5·IQR`, at most `q1`.
    pub whisker_lo: f64,
    /// Upper whisker end: largest value `≤ q3 + 1.5·IQR`, at least `q3`.
    pub whisker_hi: f64,
    /// Values below `whisker_lo` or above `whisker_hi`, ascending.
    pub outliers: Vec<f64>,
    /// Number of finite values the statistics were computed from.
    pub n: usize,
}

/// One latency distribution, e.g. one pipeline stage.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct LatencySeries {
    /// Name shown under the box, e.g. "skeletonize".
    pub label: String,
    /// Latencies in milliseconds; values that are not finite or not `> 0` are ignored.
    pub values_ms: Vec<f64>,
}

/// Why a figure could not be written.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// The requested image size is outside the supported range.
    #[error(
        "cannot draw {path}: image size {width}x{height} px is outside {MIN_SIZE_PX}..={MAX_SIZE_PX} px per side; \
         ask for a size like 1200x700"
    )]
    InvalidSize {
        /// The file that was to be written.
        path: PathBuf,
        /// Requested width in pixels.
        width: u32,
        /// Requested height in pixels.
        height: u32,
    },
    /// The embedded font could not be parsed by ab_glyph (a build problem, not an input problem).
    #[error("the embedded DejaVu Sans font could not be registered with plotters; the binary was built with a broken assets/DejaVuSans.ttf")]
    Font,
    /// plotters reported an error while drawing.
    #[error("drawing {path} failed: {message}")]
    Draw {
        /// The file that was to be written.
        path: PathBuf,
        /// plotters' error message.
        message: String,
    },
    /// PNG encoding failed.
    #[error("encoding {path} as PNG failed: {error}")]
    Encode {
        /// The file that was to be written.
        path: PathBuf,
        /// The encoder's error (in the message, not as a `source`: a chain prints it once).
        error: image::ImageError,
    },
    /// Writing the PNG file failed (missing directory, permissions, disk full).
    #[error(
        "cannot write plot to {path}: {error}; check that the directory exists and is writable"
    )]
    Io {
        /// The file that could not be written.
        path: PathBuf,
        /// The underlying I/O error (in the message, not as a `source`: a chain prints it once).
        error: std::io::Error,
    },
}

// ---------------------------------------------------------------------------------------------
// Statistics
// ---------------------------------------------------------------------------------------------

/// Box-plot statistics of the finite values in `values`; `None` when there is none.
///
/// Quartiles by linear interpolation (NumPy's default), Tukey whiskers at 1.5 IQR clipped to the
/// data, outliers beyond the whiskers; see the module docs.
pub fn box_stats(values: &[f64]) -> Option<BoxStats> {
    let mut sorted: Vec<f64> = values.iter().copied().filter(|v| v.is_finite()).collect();
    if sorted.is_empty() {
        return None;
    }
    sorted.sort_by(f64::total_cmp);
    let q1 = quantile(&sorted, 0.25);
    let median = quantile(&sorted, 0.5);
    let q3 = quantile(&sorted, 0.75);
    let iqr = q3 - q1;
    let lo_fence = q1 - 1.5 * iqr;
    let hi_fence = q3 + 1.5 * iqr;
    let whisker_lo = sorted
        .iter()
        .copied()
        .find(|&v| v >= lo_fence)
        .map_or(q1, |v| v.min(q1));
    let whisker_hi = sorted
        .iter()
        .rev()
        .copied()
        .find(|&v| v <= hi_fence)
        .map_or(q3, |v| v.max(q3));
    let outliers = sorted
        .iter()
        .copied()
        .filter(|&v| v < whisker_lo || v > whisker_hi)
        .collect();
    Some(BoxStats {
        min: sorted[0],
        q1,
        median,
        q3,
        max: sorted[sorted.len() - 1],
        whisker_lo,
        whisker_hi,
        outliers,
        n: sorted.len(),
    })
}

/// Percentile `p` in `[0, 1]` of the finite values of `values` (linear interpolation); `None`
/// when there is none.
pub fn percentile(values: &[f64], p: f64) -> Option<f64> {
    let mut sorted: Vec<f64> = values.iter().copied().filter(|v| v.is_finite()).collect();
    if sorted.is_empty() {
        return None;
    }
    sorted.sort_by(f64::total_cmp);
    Some(quantile(&sorted, p))
}

// ---------------------------------------------------------------------------------------------
// Text
// ---------------------------------------------------------------------------------------------

/// The embedded font, parsed once.
fn face() -> Result<&'static FontRef<'static>, PlotError> {
    static FACE: OnceLock<Option<FontRef<'static>>> = OnceLock::new();
    FACE.get_or_init(|| FontRef::try_from_slice(FONT_TTF).ok())
        .as_ref()
        .ok_or(PlotError::Font)
}

/// Registers the embedded font with plotters once per process, so that any text plotters draws
/// itself (captions, mesh labels) uses it too instead of failing for lack of a font backend.
fn register_plotters_font() -> Result<(), PlotError> {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    let ok = *REGISTERED.get_or_init(|| {
        plotters::style::register_font(FONT_FAMILY, FontStyle::Normal, FONT_TTF).is_ok()
    });
    if ok {
        Ok(())
    } else {
        Err(PlotError::Font)
    }
}

/// Text direction.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Rotation {
    /// Left to right.
    None,
    /// Bottom to top (y axis description).
    Ccw90,
}

/// One queued text item; `pos` is the anchor point in image pixels, `anchor` says which point of
/// the text's bounding box (after rotation) sits there.
#[derive(Clone)]
struct TextItem {
    text: String,
    size: f64,
    color: RGBColor,
    pos: (i32, i32),
    anchor: (HPos, VPos),
    rotation: Rotation,
}

/// Text measured and rasterised with ab_glyph directly, blended into the RGB buffer after the
/// shapes. (plotters 0.3.7's ab_glyph path truncates each glyph's vertical offset towards zero,
/// which lifts short glyphs such as '.' by a pixel: "1.99" reads "1·99" at small sizes.)
struct TextLayer {
    face: &'static FontRef<'static>,
    items: Vec<TextItem>,
}

impl TextLayer {
    fn new(face: &'static FontRef<'static>) -> Self {
        Self {
            face,
            items: Vec::new(),
        }
    }

    /// Advance width of `text` in pixels at `size` (ab_glyph pixel scale = line height).
    fn width(&self, text: &str, size: f64) -> f64 {
        let font = self.face.as_scaled(PxScale::from(size as f32));
        let mut caret = 0.0f32;
        let mut prev: Option<GlyphId> = None;
        for c in text.chars() {
            let id = font.glyph_id(c);
            if let Some(p) = prev {
                caret += font.kern(p, id);
            }
            caret += font.h_advance(id);
            prev = Some(id);
        }
        f64::from(caret)
    }

    /// Height of a line of text at `size` (ascent − descent).
    fn height(&self, size: f64) -> f64 {
        let font = self.face.as_scaled(PxScale::from(size as f32));
        f64::from(font.ascent() - font.descent())
    }

    fn push(
        &mut self,
        text: &str,
        size: f64,
        color: RGBColor,
        pos: (i32, i32),
        anchor: (HPos, VPos),
    ) {
        self.push_rotated(text, size, color, pos, anchor, Rotation::None);
    }

    fn push_rotated(
        &mut self,
        text: &str,
        size: f64,
        color: RGBColor,
        pos: (i32, i32),
        anchor: (HPos, VPos),
        rotation: Rotation,
    ) {
        if text.is_empty() {
            return;
        }
        self.items.push(TextItem {
            text: text.to_string(),
            size,
            color,
            pos,
            anchor,
            rotation,
        });
    }

    /// Greedy word wrap of `text` into lines no wider than `max_w` pixels (a single over-long
    /// word stays on its own line).
    fn wrap(&self, text: &str, size: f64, max_w: f64) -> Vec<String> {
        let mut lines: Vec<String> = Vec::new();
        let mut current = String::new();
        for word in text.split_whitespace() {
            if current.is_empty() {
                current = word.to_string();
                continue;
            }
            let candidate = format!("{current} {word}");
            if self.width(&candidate, size) <= max_w {
                current = candidate;
            } else {
                lines.push(std::mem::take(&mut current));
                current = word.to_string();
            }
        }
        if !current.is_empty() {
            lines.push(current);
        }
        lines
    }

    /// Blends every queued item into `rgb` (row-major RGB8, `w` × `h`).
    fn blit(&self, rgb: &mut [u8], (w, h): (u32, u32)) {
        for item in &self.items {
            self.blit_item(item, rgb, (w, h));
        }
    }

    fn blit_item(&self, item: &TextItem, rgb: &mut [u8], (w, h): (u32, u32)) {
        let scale = PxScale::from(item.size as f32);
        let font = self.face.as_scaled(scale);
        let ascent = font.ascent();
        let text_w = self.width(&item.text, item.size).ceil() as i32;
        let text_h = self.height(item.size).ceil() as i32;
        let (box_w, box_h) = match item.rotation {
            Rotation::None => (text_w, text_h),
            Rotation::Ccw90 => (text_h, text_w),
        };
        let left = item.pos.0
            - match item.anchor.0 {
                HPos::Left => 0,
                HPos::Center => box_w / 2,
                HPos::Right => box_w,
            };
        let top = item.pos.1
            - match item.anchor.1 {
                VPos::Top => 0,
                VPos::Center => box_h / 2,
                VPos::Bottom => box_h,
            };
        let RGBColor(cr, cg, cb) = item.color;
        let color = [f32::from(cr), f32::from(cg), f32::from(cb)];
        let mut put = |x: i32, y: i32, coverage: f32| {
            if x < 0 || y < 0 || x >= w as i32 || y >= h as i32 {
                return;
            }
            let a = coverage.clamp(0.0, 1.0);
            let i = (y as usize * w as usize + x as usize) * 3;
            if let Some(px) = rgb.get_mut(i..i + 3) {
                for (p, c) in px.iter_mut().zip(color) {
                    let v = f32::from(*p) + (c - f32::from(*p)) * a;
                    *p = v.round().clamp(0.0, 255.0) as u8;
                }
            }
        };

        let mut caret = 0.0f32;
        let mut prev: Option<GlyphId> = None;
        for c in item.text.chars() {
            let id = font.glyph_id(c);
            if let Some(p) = prev {
                caret += font.kern(p, id);
            }
            let glyph = id.with_scale_and_position(scale, point(caret, ascent));
            caret += font.h_advance(id);
            prev = Some(id);
            let Some(outline) = self.face.outline_glyph(glyph) else {
                continue;
            };
            let bounds = outline.px_bounds();
            let (gx, gy) = (bounds.min.x as i32, bounds.min.y as i32);
            outline.draw(|x, y, coverage| {
                // (tx, ty): pixel in the unrotated text box.
                let (tx, ty) = (gx + x as i32, gy + y as i32);
                let (bx, by) = match item.rotation {
                    Rotation::None => (tx, ty),
                    Rotation::Ccw90 => (ty, text_w - 1 - tx),
                };
                put(left + bx, top + by, coverage);
            });
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Layout helpers
// ---------------------------------------------------------------------------------------------

type Root<'b> = DrawingArea<BitMapBackend<'b>, Shift>;
type Chart<'b, 'c> =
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
struct Metrics {
    scale: f64,
}

impl Metrics {
    fn new((w, h): (u32, u32)) -> Self {
        let scale = (f64::from(w) / 1200.0).min(f64::from(h) / 700.0);
        Self {
            scale: scale.clamp(0.45, 6.0),
        }
    }
    fn px(&self, base: f64) -> f64 {
        base * self.scale
    }
    fn ipx(&self, base: f64) -> i32 {
        self.px(base).round() as i32
    }
    fn upx(&self, base: f64) -> u32 {
        self.px(base).round().max(1.0) as u32
    }
    fn title(&self) -> f64 {
        self.px(28.0)
    }
    fn axis_label(&self) -> f64 {
        self.px(21.0)
    }
    fn tick(&self) -> f64 {
        self.px(18.0)
    }
    fn group(&self) -> f64 {
        self.px(19.0)
    }
    fn legend(&self) -> f64 {
        self.px(19.0)
    }
    fn small(&self) -> f64 {
        self.px(15.5)
    }
}

/// Ticks at a "nice" step (1, 2, 2.5 or 5 × 10^k) covering `[lo, hi]` with about `target`
/// intervals, and the decimals needed to print them.
fn nice_ticks(lo: f64, hi: f64, target: usize) -> (Vec<f64>, usize) {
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
fn format_tick(v: f64, decimals: usize) -> String {
    let s = format!("{v:.decimals$}");
    match s.strip_prefix('-') {
        Some(rest) if rest.chars().all(|c| c == '0' || c == '.') => rest.to_string(),
        Some(rest) => format!("\u{2212}{rest}"),
        None => s,
    }
}

/// Queues the title centred in the top band; returns the band height.
fn draw_title(text: &mut TextLayer, m: &Metrics, width: u32, title: &str) -> i32 {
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

/// One legend entry: a box swatch with colour index, or the dashed reference line.
#[derive(Debug, Clone, PartialEq)]
enum LegendEntry {
    Box(usize, String),
    Reference(String),
}

/// Legend entries laid out in centred rows starting at `top`; returns the height used.
fn draw_legend(
    root: &Root<'_>,
    text: &mut TextLayer,
    m: &Metrics,
    entries: &[LegendEntry],
    top: i32,
) -> Result<i32, String> {
    if entries.is_empty() {
        return Ok(0);
    }
    let (w, _) = root.dim_in_pixel();
    let size = m.legend();
    let swatch = m.ipx(20.0);
    let line_swatch = m.ipx(40.0);
    let gap = m.ipx(8.0);
    let spacing = m.ipx(32.0);
    let row_h = m.ipx(19.0 * 1.6);
    let max_row_w = (w as i32 - m.ipx(40.0)).max(1);

    let entry_w = |e: &LegendEntry| -> i32 {
        let (sw, name) = match e {
            LegendEntry::Box(_, n) => (swatch, n),
            LegendEntry::Reference(n) => (line_swatch, n),
        };
        sw + gap + text.width(name, size).ceil() as i32
    };
    let mut rows: Vec<Vec<(&LegendEntry, i32)>> = vec![Vec::new()];
    let mut row_w = 0;
    for e in entries {
        let ew = entry_w(e);
        if row_w > 0 && row_w + spacing + ew > max_row_w {
            rows.push(Vec::new());
            row_w = 0;
        }
        row_w += if row_w == 0 { ew } else { spacing + ew };
        if let Some(row) = rows.last_mut() {
            row.push((e, ew));
        }
    }

    for (r, row) in rows.iter().enumerate() {
        let total: i32 =
            row.iter().map(|e| e.1).sum::<i32>() + spacing * (row.len() as i32 - 1).max(0);
        let mut x = (w as i32 - total) / 2;
        let cy = top + r as i32 * row_h + row_h / 2;
        for &(entry, ew) in row {
            let (sw, name) = match entry {
                LegendEntry::Box(index, name) => {
                    let y0 = cy - swatch / 2;
                    let corners = [(x, y0), (x + swatch, y0 + swatch)];
                    root.draw(&Rectangle::new(corners, box_fill_color(*index).filled()))
                        .map_err(|e| e.to_string())?;
                    root.draw(&Rectangle::new(
                        corners,
                        box_color(*index).stroke_width(m.upx(2.0)),
                    ))
                    .map_err(|e| e.to_string())?;
                    (swatch, name)
                }
                LegendEntry::Reference(name) => {
                    root.draw(&DashedPathElement::new(
                        vec![(x, cy), (x + line_swatch, cy)],
                        m.upx(10.0),
                        m.upx(6.0),
                        REFERENCE_COLOR.stroke_width(m.upx(2.5)),
                    ))
                    .map_err(|e| e.to_string())?;
                    (line_swatch, name)
                }
            };
            text.push(
                name,
                size,
                TEXT_COLOR,
                (x + sw + gap, cy),
                (HPos::Left, VPos::Center),
            );
            x += ew + spacing;
        }
    }
    Ok(rows.len() as i32 * row_h + m.ipx(4.0))
}

/// Which legend entries a box plot shows: one per box index, named from `legend` or the first
/// non-empty box label at that index, then the reference line. A box index without any name
/// gets no entry.
fn legend_entries(
    groups: &[BoxGroup],
    legend: &[&str],
    reference: Option<(f64, &str)>,
) -> Vec<LegendEntry> {
    let k_max = groups
        .iter()
        .map(|g| g.boxes.len())
        .max()
        .unwrap_or(0)
        .max(legend.len());
    let mut entries: Vec<LegendEntry> = (0..k_max)
        .filter_map(|j| {
            let name = legend
                .get(j)
                .map(|s| s.to_string())
                .filter(|s| !s.is_empty())
                .or_else(|| {
                    groups
                        .iter()
                        .filter_map(|g| g.boxes.get(j))
                        .map(|b| b.label.clone())
                        .find(|l| !l.is_empty())
                });
            name.map(|n| LegendEntry::Box(j, n))
        })
        .collect();
    if let Some((v, label)) = reference {
        if v.is_finite() && !label.is_empty() {
            entries.push(LegendEntry::Reference(label.to_string()));
        }
    }
    entries
}

/// Y range of a box plot: `[0, top]` for non-negative data, `[-m, m]` when any value (or the
/// reference line) is negative; `[0, 1]` without data.
fn box_y_range(groups: &[BoxGroup], reference: Option<f64>) -> (f64, f64) {
    let values = groups
        .iter()
        .flat_map(|g| g.boxes.iter())
        .flat_map(|b| b.values.iter().copied())
        .chain(reference)
        .filter(|v| v.is_finite());
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if lo > hi {
        return (0.0, 1.0);
    }
    if lo >= 0.0 {
        let top = hi * 1.08;
        (0.0, if top > 0.0 { top } else { 1.0 })
    } else {
        let m = lo.abs().max(hi.abs()) * 1.08;
        (-m, m)
    }
}

/// Geometry of box `j` of `k` in group `g`: (centre, half width) in x data units, where group
/// `g` spans `[g, g + 1]`.
fn box_slot(g: usize, j: usize, k: usize) -> (f64, f64) {
    let k = k.max(1) as f64;
    let slot = 0.84 / k;
    let centre = g as f64 + 0.08 + (j as f64 + 0.5) * slot;
    let half = (slot * 0.36).min(0.18);
    (centre, half)
}

/// Draws one box (whiskers, caps, box, median, outliers) at x = `centre` in data units; `map`
/// turns a value into the y data coordinate (identity, or log10 for the latency plot).
fn draw_box(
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
fn plot_rect(chart: &Chart<'_, '_>) -> (i32, i32, i32, i32) {
    let x = chart.x_range();
    let y = chart.y_range();
    let (l, b) = chart.backend_coord(&(x.start, y.start));
    let (r, t) = chart.backend_coord(&(x.end, y.end));
    (l, t, r, b)
}

/// Horizontal grid lines at `ticks` (data y), tick marks and their labels left of the axis.
fn draw_y_ticks(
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
fn draw_axes(chart: &mut Chart<'_, '_>, m: &Metrics) -> Result<(), String> {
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
fn draw_separators(chart: &mut Chart<'_, '_>, m: &Metrics, n: usize) -> Result<(), String> {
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
fn draw_no_data(text: &mut TextLayer, m: &Metrics, chart: &Chart<'_, '_>) {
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
fn render_png(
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
struct Frame {
    top: i32,
    y_area: i32,
    margin_left: i32,
    margin_right: i32,
}

impl Frame {
    fn new(text: &TextLayer, m: &Metrics, top: i32, tick_labels: &[String]) -> Self {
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

    fn plot_width(&self, width: u32) -> f64 {
        f64::from((width as i32 - self.y_area - self.margin_left - self.margin_right).max(1))
    }

    fn build<'c, 'b>(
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
    fn y_desc(&self, text: &mut TextLayer, m: &Metrics, chart: &Chart<'_, '_>, desc: &str) {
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

// ---------------------------------------------------------------------------------------------
// Box plot
// ---------------------------------------------------------------------------------------------

/// Draws a grouped box plot (see the module docs for the conventions) and writes it to `path` as
/// a PNG of `size` = (width, height) pixels; 1200×700 is the size the layout is tuned for.
pub fn box_plot_png(path: &Path, plot: &BoxPlot<'_>, size: (u32, u32)) -> Result<(), PlotError> {
    render_png(path, size, |root, text| draw_box_plot(root, text, plot))
}

fn draw_box_plot(root: &Root<'_>, text: &mut TextLayer, plot: &BoxPlot<'_>) -> Result<(), String> {
    let (w, _) = root.dim_in_pixel();
    let m = Metrics::new(root.dim_in_pixel());
    let groups = plot.groups;
    let n_groups = groups.len().max(1);
    let k_max = groups
        .iter()
        .map(|g| g.boxes.len())
        .max()
        .unwrap_or(0)
        .max(1);

    let mut top = draw_title(text, &m, w, plot.title);
    let entries = legend_entries(groups, plot.legend, plot.reference_line);
    top += draw_legend(root, text, &m, &entries, top)?;

    let reference = plot
        .reference_line
        .map(|(v, _)| v)
        .filter(|v| v.is_finite());
    let (y_lo, y_hi) = box_y_range(groups, reference);
    let (tick_values, decimals) = nice_ticks(y_lo, y_hi, 10);
    let ticks: Vec<(f64, String)> = tick_values
        .iter()
        .map(|&v| (v, format_tick(v, decimals)))
        .collect();
    let labels: Vec<String> = ticks.iter().map(|t| t.1.clone()).collect();
    let frame = Frame::new(text, &m, top, &labels);

    // Bottom area: n row plus wrapped group labels.
    let group_w_px = frame.plot_width(w) / n_groups as f64;
    let wrapped: Vec<Vec<String>> = groups
        .iter()
        .map(|g| text.wrap(&g.label, m.group(), group_w_px * 0.96))
        .collect();
    let max_lines = wrapped.iter().map(Vec::len).max().unwrap_or(1).max(1) as i32;
    let counts: Vec<Vec<usize>> = groups
        .iter()
        .map(|g| {
            g.boxes
                .iter()
                .map(|b| b.values.iter().filter(|v| v.is_finite()).count())
                .collect()
        })
        .collect();
    let box_slot_px = group_w_px * 0.84 / k_max as f64;
    let n_per_box_fits = counts
        .iter()
        .flatten()
        .all(|&n| text.width(&format!("n={n}"), m.small()) + m.px(6.0) <= box_slot_px);
    let any_boxes = counts.iter().any(|c| !c.is_empty());
    let n_row = if any_boxes {
        (text.height(m.small()) * 1.35).round() as i32
    } else {
        0
    };
    let line_h = (text.height(m.group()) * 1.15).round() as i32;
    let bottom = m.ipx(8.0) + n_row + max_lines * line_h + m.ipx(12.0);

    let mut chart = frame.build(root, &m, bottom, 0.0..n_groups as f64, y_lo..y_hi)?;
    draw_y_ticks(&mut chart, root, text, &m, &ticks)?;
    draw_separators(&mut chart, &m, groups.len())?;
    if y_lo < 0.0 {
        chart
            .draw_series([PathElement::new(
                vec![(0.0, 0.0), (n_groups as f64, 0.0)],
                RGBColor(110, 110, 110).stroke_width(m.upx(1.5)),
            )])
            .map_err(|e| e.to_string())?;
    }
    if let Some(value) = reference {
        // Drawn before the boxes, so that the boxes stay readable on top of it.
        chart
            .draw_series([DashedPathElement::new(
                vec![(0.0, value), (n_groups as f64, value)],
                m.upx(10.0),
                m.upx(6.0),
                REFERENCE_COLOR.stroke_width(m.upx(2.5)),
            )])
            .map_err(|e| e.to_string())?;
    }
    draw_axes(&mut chart, &m)?;
    frame.y_desc(text, &m, &chart, plot.y_label);
    if counts.iter().flatten().all(|&n| n == 0) {
        draw_no_data(text, &m, &chart);
    }

    let (_, _, _, axis_y) = plot_rect(&chart);
    let n_y = axis_y + m.ipx(8.0);
    for (g, group) in groups.iter().enumerate() {
        for (j, series) in group.boxes.iter().enumerate() {
            if let Some(stats) = box_stats(&series.values) {
                draw_box(&mut chart, &m, &stats, box_slot(g, j, k_max), j, &|v| v)?;
            }
        }
        // n: once per group when all its boxes agree, else under each box when that fits,
        // else "n=a/b/c" in box order.
        let group_counts = counts.get(g).map_or(&[][..], Vec::as_slice);
        let (gx, _) = chart.backend_coord(&(g as f64 + 0.5, y_lo));
        let anchor = (HPos::Center, VPos::Top);
        if let Some(&first) = group_counts.first() {
            if group_counts.iter().all(|&n| n == first) {
                let label = if group_counts.len() > 1 {
                    format!("n={first} each")
                } else {
                    format!("n={first}")
                };
                text.push(&label, m.small(), SUBTLE_TEXT_COLOR, (gx, n_y), anchor);
            } else if n_per_box_fits {
                for (j, n) in group_counts.iter().enumerate() {
                    let (x, _) = chart.backend_coord(&(box_slot(g, j, k_max).0, y_lo));
                    let label = format!("n={n}");
                    text.push(&label, m.small(), SUBTLE_TEXT_COLOR, (x, n_y), anchor);
                }
            } else {
                let joined: Vec<String> = group_counts.iter().map(usize::to_string).collect();
                let label = format!("n={}", joined.join("/"));
                text.push(&label, m.small(), SUBTLE_TEXT_COLOR, (gx, n_y), anchor);
            }
        }
        let mut y = n_y + n_row;
        for line in wrapped.get(g).map_or(&[][..], Vec::as_slice) {
            text.push(line, m.group(), TEXT_COLOR, (gx, y), anchor);
            y += line_h;
        }
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// Latency plot
// ---------------------------------------------------------------------------------------------

/// Draws one box per latency series on a log10 millisecond axis, with n, p50 / p99 and max under
/// each box, and writes it to `path` as a PNG of `size` = (width, height) pixels.
///
/// Values that are not finite or not `> 0` are ignored (they cannot be placed on a log axis);
/// `n` under each box counts the values used.
pub fn latency_png(
    path: &Path,
    title: &str,
    series: &[LatencySeries],
    size: (u32, u32),
) -> Result<(), PlotError> {
    render_png(path, size, |root, text| {
        draw_latency(root, text, title, series)
    })
}

/// Human-readable milliseconds with about three significant digits.
fn format_ms(v: f64) -> String {
    let a = v.abs();
    if a >= 100.0 {
        format!("{v:.0}")
    } else if a >= 10.0 {
        format!("{v:.1}")
    } else if a >= 1.0 {
        format!("{v:.2}")
    } else if a >= 0.01 {
        format!("{v:.3}")
    } else {
        format!("{v:.1e}")
    }
}

/// Label of the decade 10^`d` ms: "0.01", "0.1", "1", "10", "100", … ("1e-7" beyond 6 digits).
fn format_decade(d: i32) -> String {
    match d {
        0..=6 => format!("{}", 10u64.pow(d.unsigned_abs())),
        -6..=-1 => format!("{:.*}", d.unsigned_abs() as usize, 10f64.powi(d)),
        _ => format!("1e{d}"),
    }
}

/// Log10 decade range `[lo, hi]` (integers, `hi > lo`) covering all positive finite values.
fn latency_decades(series: &[LatencySeries]) -> (i32, i32) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in series
        .iter()
        .flat_map(|s| s.values_ms.iter().copied())
        .filter(|v| v.is_finite() && *v > 0.0)
    {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if lo > hi {
        return (0, 1);
    }
    let lo_d = lo.log10().floor().clamp(-12.0, 12.0) as i32;
    let hi_d = (hi.log10().ceil().clamp(-12.0, 12.0) as i32).max(lo_d + 1);
    (lo_d, hi_d)
}

fn draw_latency(
    root: &Root<'_>,
    text: &mut TextLayer,
    title: &str,
    series: &[LatencySeries],
) -> Result<(), String> {
    let (w, _) = root.dim_in_pixel();
    let m = Metrics::new(root.dim_in_pixel());
    let n_series = series.len().max(1);
    let top = draw_title(text, &m, w, title) + m.ipx(6.0);

    let (lo_d, hi_d) = latency_decades(series);
    let (y_lo, y_hi) = (f64::from(lo_d), f64::from(hi_d));
    let ticks: Vec<(f64, String)> = (lo_d..=hi_d)
        .map(|d| (f64::from(d), format_decade(d)))
        .collect();
    let labels: Vec<String> = ticks.iter().map(|t| t.1.clone()).collect();
    let frame = Frame::new(text, &m, top, &labels);

    let slot_px = frame.plot_width(w) / n_series as f64;
    let wrapped: Vec<Vec<String>> = series
        .iter()
        .map(|s| text.wrap(&s.label, m.group(), slot_px * 0.96))
        .collect();
    let max_lines = wrapped.iter().map(Vec::len).max().unwrap_or(1).max(1) as i32;
    let line_h = (text.height(m.group()) * 1.15).round() as i32;
    let small_h = (text.height(m.small()) * 1.25).round() as i32;
    let stat_lines = 3; // n, p50 / p99, max
    let bottom = m.ipx(8.0) + max_lines * line_h + m.ipx(4.0) + stat_lines * small_h + m.ipx(12.0);

    let mut chart = frame.build(root, &m, bottom, 0.0..n_series as f64, y_lo..y_hi)?;
    // Light grid at 2·10^k and 5·10^k, labelled grid at the decades.
    chart
        .draw_series((lo_d..hi_d).flat_map(|d| {
            [2.0f64, 5.0].map(|f| {
                let y = f64::from(d) + f.log10();
                PathElement::new(
                    vec![(0.0, y), (n_series as f64, y)],
                    RGBColor(242, 242, 242).stroke_width(1),
                )
            })
        }))
        .map_err(|e| e.to_string())?;
    draw_y_ticks(&mut chart, root, text, &m, &ticks)?;
    draw_separators(&mut chart, &m, series.len())?;
    draw_axes(&mut chart, &m)?;
    frame.y_desc(text, &m, &chart, "latency [ms] (log scale)");
    let has_data = series
        .iter()
        .flat_map(|s| s.values_ms.iter())
        .any(|v| v.is_finite() && *v > 0.0);
    if !has_data {
        draw_no_data(text, &m, &chart);
    }

    let (_, _, _, axis_y) = plot_rect(&chart);
    for (i, s) in series.iter().enumerate() {
        let positive: Vec<f64> = s
            .values_ms
            .iter()
            .copied()
            .filter(|v| v.is_finite() && *v > 0.0)
            .collect();
        let slot = box_slot(i, 0, 1);
        let stats = box_stats(&positive);
        if let Some(stats) = &stats {
            draw_box(&mut chart, &m, stats, slot, i, &f64::log10)?;
        }
        let (x, _) = chart.backend_coord(&(slot.0, y_lo));
        let mut y = axis_y + m.ipx(8.0);
        for line in wrapped.get(i).map_or(&[][..], Vec::as_slice) {
            text.push(
                line,
                m.group(),
                TEXT_COLOR,
                (x, y),
                (HPos::Center, VPos::Top),
            );
            y += line_h;
        }
        // Align the statistics rows across series, whatever the label's line count.
        let mut y = axis_y + m.ipx(8.0) + max_lines * line_h + m.ipx(4.0);
        let n = stats.as_ref().map_or(0, |st| st.n);
        let mut lines = vec![format!("n={n}")];
        if let (Some(p50), Some(p99), Some(st)) = (
            percentile(&positive, 0.5),
            percentile(&positive, 0.99),
            &stats,
        ) {
            lines.push(format!("p50 {}  p99 {}", format_ms(p50), format_ms(p99)));
            lines.push(format!("max {} ms", format_ms(st.max)));
        }
        for line in &lines {
            text.push(
                line,
                m.small(),
                SUBTLE_TEXT_COLOR,
                (x, y),
                (HPos::Center, VPos::Top),
            );
            y += small_h;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() <= 1e-12 * (1.0 + a.abs().max(b.abs()))
    }

    #[test]
    fn stats_ten_values_with_one_high_outlier() {
        // sorted 1..=9, 100; n = 10, positions 2.25 / 4.5 / 6.75 (numpy: 3.25, 5.5, 7.75)
        let mut v: Vec<f64> = (1..=9).map(f64::from).collect();
        v.push(100.0);
        v.reverse();
        let s = box_stats(&v).unwrap();
        assert_eq!(s.n, 10);
        assert!(close(s.q1, 3.25), "q1 {}", s.q1);
        assert!(close(s.median, 5.5), "median {}", s.median);
        assert!(close(s.q3, 7.75), "q3 {}", s.q3);
        // IQR 4.5 → fences -3.5 and 14.5
        assert_eq!(s.whisker_lo, 1.0);
        assert_eq!(s.whisker_hi, 9.0);
        assert_eq!(s.outliers, vec![100.0]);
        assert_eq!((s.min, s.max), (1.0, 100.0));
    }

    #[test]
    fn stats_ignore_non_finite() {
        let v = [
            f64::NAN,
            2.0,
            f64::INFINITY,
            4.0,
            f64::NEG_INFINITY,
            1.0,
            3.0,
        ];
        let s = box_stats(&v).unwrap();
        assert_eq!(s.n, 4);
        // positions 0.75 / 1.5 / 2.25 of [1, 2, 3, 4]
        assert!(close(s.q1, 1.75));
        assert!(close(s.median, 2.5));
        assert!(close(s.q3, 3.25));
        assert_eq!((s.whisker_lo, s.whisker_hi), (1.0, 4.0));
        assert!(s.outliers.is_empty());
    }

    #[test]
    fn stats_negative_outlier_and_signed_data() {
        // sorted [-50, 0, 1, 2, 3, 4]; positions 1.25 / 2.5 / 3.75
        let s = box_stats(&[3.0, -50.0, 0.0, 4.0, 1.0, 2.0]).unwrap();
        assert!(close(s.q1, 0.25));
        assert!(close(s.median, 1.5));
        assert!(close(s.q3, 2.75));
        // IQR 2.5 → fences -3.5 and 6.5
        assert_eq!((s.whisker_lo, s.whisker_hi), (0.0, 4.0));
        assert_eq!(s.outliers, vec![-50.0]);
        assert_eq!(s.min, -50.0);
    }

    #[test]
    fn stats_outliers_on_both_sides() {
        // sorted [-20, 10, 11, 12, 13, 14, 15, 40]; n = 8, positions 1.75 / 3.5 / 5.25
        let s = box_stats(&[10.0, 11.0, 12.0, 13.0, 14.0, 15.0, -20.0, 40.0]).unwrap();
        assert!(close(s.q1, 10.75));
        assert!(close(s.median, 12.5));
        assert!(close(s.q3, 14.25));
        // IQR 3.5 → fences 5.5 and 19.5
        assert_eq!((s.whisker_lo, s.whisker_hi), (10.0, 15.0));
        assert_eq!(s.outliers, vec![-20.0, 40.0]);
    }

    #[test]
    fn stats_whisker_collapses_onto_box_edge() {
        // sorted [0, 0, 100 × 6]; q1 at position 1.75 = 75, q3 = 100, IQR 25, lower fence 37.5:
        // the smallest value ≥ 37.5 is 100 > q1, so the lower whisker sits on q1 and both zeros
        // are outliers (matplotlib does the same).
        let mut v = vec![0.0, 0.0];
        v.extend([100.0; 6]);
        let s = box_stats(&v).unwrap();
        assert!(close(s.q1, 75.0));
        assert_eq!(s.q3, 100.0);
        assert_eq!(s.whisker_lo, 75.0);
        assert_eq!(s.whisker_hi, 100.0);
        assert_eq!(s.outliers, vec![0.0, 0.0]);
    }

    #[test]
    fn stats_single_value_and_empty() {
        let s = box_stats(&[7.5]).unwrap();
        assert_eq!(
            (
                s.min,
                s.q1,
                s.median,
                s.q3,
                s.max,
                s.whisker_lo,
                s.whisker_hi
            ),
            (7.5, 7.5, 7.5, 7.5, 7.5, 7.5, 7.5)
        );
        assert_eq!(s.n, 1);
        assert!(s.outliers.is_empty());
        assert!(box_stats(&[]).is_none());
        assert!(box_stats(&[f64::NAN, f64::INFINITY]).is_none());
    }

    #[test]
    fn percentile_matches_numpy_linear() {
        let v = [15.0, 20.0, 35.0, 40.0, 50.0];
        // numpy: percentile(v, 40) = 29.0, percentile(v, 99) = 49.6
        assert!(close(percentile(&v, 0.4).unwrap(), 29.0));
        assert!(close(percentile(&v, 0.99).unwrap(), 49.6));
        assert_eq!(percentile(&v, 0.0), Some(15.0));
        assert_eq!(percentile(&v, 1.0), Some(50.0));
        assert_eq!(percentile(&[f64::NAN], 0.5), None);
    }

    fn group(label: &str, boxes: &[&[f64]]) -> BoxGroup {
        BoxGroup {
            label: label.to_string(),
            boxes: boxes
                .iter()
                .enumerate()
                .map(|(i, v)| BoxSeries {
                    label: format!("config {i}"),
                    values: v.to_vec(),
                })
                .collect(),
        }
    }

    #[test]
    fn y_range_non_negative_starts_at_zero() {
        let g = [group("a", &[&[3.0, 5.0, 10.0]])];
        let (lo, hi) = box_y_range(&g, None);
        assert_eq!(lo, 0.0);
        assert!(hi > 10.0 && hi < 12.0);
        // the reference line is included in the range
        let (lo, hi) = box_y_range(&g, Some(20.0));
        assert_eq!(lo, 0.0);
        assert!(hi > 20.0);
    }

    #[test]
    fn y_range_signed_is_symmetric() {
        let g = [
            group("x", &[&[-3.0, 1.0]]),
            group("norm", &[&[2.0, 15.0, f64::NAN]]),
        ];
        let (lo, hi) = box_y_range(&g, None);
        assert_eq!(lo, -hi);
        assert!(hi > 15.0 && hi < 17.0);
    }

    #[test]
    fn y_range_without_data() {
        assert_eq!(box_y_range(&[], None), (0.0, 1.0));
        let g = [group("nan", &[&[f64::NAN], &[]])];
        assert_eq!(box_y_range(&g, None), (0.0, 1.0));
        let zeros = [group("z", &[&[0.0, 0.0]])];
        assert_eq!(box_y_range(&zeros, None), (0.0, 1.0));
    }

    #[test]
    fn legend_falls_back_to_box_labels_and_lists_the_reference() {
        let g = [group("a", &[&[1.0], &[2.0], &[3.0]])];
        let e = legend_entries(&g, &["first", ""], Some((5.0, "target")));
        assert_eq!(
            e,
            [
                LegendEntry::Box(0, "first".into()),
                LegendEntry::Box(1, "config 1".into()),
                LegendEntry::Box(2, "config 2".into()),
                LegendEntry::Reference("target".into()),
            ]
        );
        assert!(legend_entries(&[], &[], None).is_empty());
        // a reference at NaN is not drawn, so it is not listed either
        assert!(legend_entries(&[], &[], Some((f64::NAN, "x"))).is_empty());
    }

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
        assert_eq!(format_ms(1234.4), "1234");
        assert_eq!(format_ms(2.5), "2.50");
        assert_eq!(format_ms(0.25), "0.250");
        assert_eq!(format_decade(-2), "0.01");
        assert_eq!(format_decade(0), "1");
        assert_eq!(format_decade(3), "1000");
        assert_eq!(format_decade(-9), "1e-9");
    }

    #[test]
    fn latency_decades_cover_data() {
        let s = [LatencySeries {
            label: "a".into(),
            values_ms: vec![0.3, 12.0, 0.0, -1.0, f64::NAN],
        }];
        assert_eq!(latency_decades(&s), (-1, 2));
        assert_eq!(latency_decades(&[]), (0, 1));
        let exact = [LatencySeries {
            label: "b".into(),
            values_ms: vec![10.0],
        }];
        assert_eq!(latency_decades(&exact), (1, 2));
    }

    // ---- PNG round trips ------------------------------------------------------------------

    fn decode(path: &Path) -> image::RgbImage {
        image::open(path).unwrap().to_rgb8()
    }

    fn count(img: &image::RgbImage, c: RGBColor) -> usize {
        img.pixels().filter(|p| p.0 == [c.0, c.1, c.2]).count()
    }

    fn dark_pixels_in_rows(img: &image::RgbImage, rows: std::ops::Range<u32>) -> usize {
        rows.flat_map(|y| (0..img.width()).map(move |x| (x, y)))
            .filter(|&(x, y)| img.get_pixel(x, y).0.iter().all(|&c| c < 100))
            .count()
    }

    fn thesis_like_groups() -> Vec<BoxGroup> {
        let a: Vec<f64> = (0..30).map(|i| 10.0 + f64::from(i % 10)).collect();
        let b: Vec<f64> = (0..30).map(|i| 20.0 + f64::from(i % 7) * 2.0).collect();
        let mut c = a.clone();
        c.push(85.0); // outlier
        vec![
            group("Cable / Black", &[&a, &b]),
            group("Tube / Wood", &[&c, &b]),
        ]
    }

    #[test]
    fn box_plot_png_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("box.png");
        let groups = thesis_like_groups();
        let plot = BoxPlot {
            title: "Reconstruction error",
            y_label: "error [mm]",
            groups: &groups,
            legend: &["method", "variant"],
            reference_line: Some((30.0, "target 30 mm")),
        };
        box_plot_png(&path, &plot, (1200, 700)).unwrap();
        let img = decode(&path);
        assert_eq!(img.dimensions(), (1200, 700));
        assert_eq!(img.get_pixel(0, 0).0, [255, 255, 255]);
        assert_eq!(img.get_pixel(1199, 699).0, [255, 255, 255]);
        for j in 0..2 {
            assert!(count(&img, box_fill_color(j)) > 2000, "fill of box {j}");
            assert!(count(&img, box_color(j)) > 200, "outline of box {j}");
        }
        assert!(count(&img, REFERENCE_COLOR) > 200, "reference line");
        assert!(
            count(&img, box_fill_color(2)) == 0,
            "no third configuration"
        );
        // the title was rendered with the embedded font
        assert!(dark_pixels_in_rows(&img, 0..45) > 100);
    }

    #[test]
    fn signed_box_plot_has_boxes_on_both_sides_of_zero() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("signed.png");
        let neg: Vec<f64> = (0..20).map(|i| -30.0 - f64::from(i)).collect();
        let pos: Vec<f64> = (0..20).map(|i| 30.0 + f64::from(i)).collect();
        let groups = [group("x", &[&neg]), group("norm", &[&pos])];
        let plot = BoxPlot {
            title: "",
            y_label: "grasp error [mm]",
            groups: &groups,
            legend: &[],
            reference_line: None,
        };
        box_plot_png(&path, &plot, (800, 600)).unwrap();
        let img = decode(&path);
        assert_eq!(img.dimensions(), (800, 600));
        let fill = box_fill_color(0);
        let rows: Vec<u32> = img
            .enumerate_pixels()
            .filter(|(_, _, p)| p.0 == [fill.0, fill.1, fill.2])
            .map(|(_, y, _)| y)
            .collect();
        let (min_y, max_y) = (rows.iter().min().unwrap(), rows.iter().max().unwrap());
        // symmetric axis: the two boxes mirror each other about the middle of the plot
        let mid = f64::from(min_y + max_y) / 2.0;
        let upper = rows.iter().filter(|&&y| f64::from(y) < mid).count();
        let lower = rows.len() - upper;
        assert!(upper > 500 && lower > 500, "upper {upper} lower {lower}");
        assert!((upper as f64 / lower as f64 - 1.0).abs() < 0.1);
    }

    #[test]
    fn empty_and_nan_input_draws_an_empty_plot() {
        let dir = tempfile::tempdir().unwrap();
        let groups = [
            group("empty box", &[&[], &[f64::NAN, f64::INFINITY]]),
            BoxGroup {
                label: "no boxes".into(),
                boxes: vec![],
            },
        ];
        for (name, groups) in [("nan.png", &groups[..]), ("none.png", &[][..])] {
            let path = dir.path().join(name);
            let plot = BoxPlot {
                title: "Nothing",
                y_label: "error [mm]",
                groups,
                legend: &["a", "b"],
                reference_line: Some((f64::NAN, "ignored")),
            };
            box_plot_png(&path, &plot, (1200, 700)).unwrap();
            let img = decode(&path);
            assert_eq!(img.dimensions(), (1200, 700));
            assert_eq!(img.get_pixel(1199, 699).0, [255, 255, 255]);
            // legend swatches only: no box was drawn
            let fill = count(&img, box_fill_color(0));
            assert!(fill > 0 && fill < 600, "fill {fill}");
            assert!(dark_pixels_in_rows(&img, 0..700) > 500, "axes and text");
        }
    }

    #[test]
    fn write_error_names_the_path() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("missing-dir").join("box.png");
        let groups = thesis_like_groups();
        let plot = BoxPlot {
            title: "t",
            y_label: "y",
            groups: &groups,
            legend: &[],
            reference_line: None,
        };
        let err = box_plot_png(&path, &plot, (1200, 700)).unwrap_err();
        assert!(matches!(err, PlotError::Io { .. }), "{err:?}");
        assert!(err.to_string().contains("missing-dir"), "{err}");
    }

    #[test]
    fn invalid_size_is_an_error() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("tiny.png");
        let err = latency_png(&path, "t", &[], (0, 700)).unwrap_err();
        assert!(
            matches!(err, PlotError::InvalidSize { width: 0, .. }),
            "{err:?}"
        );
        assert!(!path.exists());
    }

    #[test]
    fn latency_png_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("latency.png");
        let series = vec![
            LatencySeries {
                label: "segment".into(),
                values_ms: (1..200).map(|i| 5.0 + f64::from(i % 17) * 0.3).collect(),
            },
            LatencySeries {
                label: "refine".into(),
                values_ms: (1..200)
                    .map(|i| 40.0 + f64::from(i % 23))
                    .chain([400.0])
                    .collect(),
            },
            LatencySeries {
                label: "nothing valid".into(),
                values_ms: vec![0.0, -1.0, f64::NAN],
            },
        ];
        latency_png(&path, "Stage latency", &series, (1200, 700)).unwrap();
        let img = decode(&path);
        assert_eq!(img.dimensions(), (1200, 700));
        assert_eq!(img.get_pixel(0, 0).0, [255, 255, 255]);
        assert!(count(&img, box_fill_color(0)) > 1000);
        assert!(count(&img, box_fill_color(1)) > 1000);
        assert_eq!(count(&img, box_fill_color(2)), 0, "no valid values, no box");
        assert!(dark_pixels_in_rows(&img, 0..45) > 100, "title");

        let empty = dir.path().join("latency-empty.png");
        latency_png(&empty, "", &[], (640, 480)).unwrap();
        assert_eq!(decode(&empty).dimensions(), (640, 480));
    }
}
