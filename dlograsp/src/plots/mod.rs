//! PNG figures for the benchmark report: grouped box plots and a latency plot.
//!
//! The box plots follow the layout of the thesis' Figs. 5.5 and 5.6 (Section 5.6): one group of
//! boxes per condition (e.g. "Cable / Black", or the grasp-error components x, y, z and the norm),
//! with one box per configuration inside each group so that configurations can be compared side
//! by side. Box `j` of every group gets colour `j` and the legend entry `j`.
//!
//! One module per concern: [`stats`] (box statistics and percentiles), [`boxplot`] (the grouped
//! box plot), [`latency`] (the latency plot); privately `text` (the embedded font and the text
//! layer) and `canvas` (palette, scaled sizes, axes, the box glyph, PNG output).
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

mod canvas;
mod text;

pub mod boxplot;
pub mod latency;
pub mod stats;

pub use boxplot::{box_plot_png, BoxGroup, BoxPlot, BoxSeries};
pub use latency::{latency_png, LatencySeries};
pub use stats::{box_stats, percentile, BoxStats};

use std::path::PathBuf;

/// Smallest accepted image side in pixels; below this the layout has no room for a plot.
pub const MIN_SIZE_PX: u32 = 200;
/// Largest accepted image side in pixels (a 16384² RGB buffer is 768 MiB).
pub const MAX_SIZE_PX: u32 = 16384;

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

/// Helpers of the figure tests: reading a PNG back and counting its pixels.
#[cfg(test)]
mod test_util {
    use plotters::style::RGBColor;
    use std::path::Path;

    pub(super) fn close(a: f64, b: f64) -> bool {
        (a - b).abs() <= 1e-12 * (1.0 + a.abs().max(b.abs()))
    }

    pub(super) fn decode(path: &Path) -> image::RgbImage {
        image::open(path).unwrap().to_rgb8()
    }

    pub(super) fn count(img: &image::RgbImage, c: RGBColor) -> usize {
        img.pixels().filter(|p| p.0 == [c.0, c.1, c.2]).count()
    }

    pub(super) fn dark_pixels_in_rows(img: &image::RgbImage, rows: std::ops::Range<u32>) -> usize {
        rows.flat_map(|y| (0..img.width()).map(move |x| (x, y)))
            .filter(|&(x, y)| img.get_pixel(x, y).0.iter().all(|&c| c < 100))
            .count()
    }
}
