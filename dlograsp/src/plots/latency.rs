//! The latency plot: one box per series (e.g. one pipeline stage) on a logarithmic (base 10)
//! millisecond axis, with the box plot's whisker rule, and n, p50 / p99 and max printed under
//! each box.
//!
//! Values that are not finite or not `> 0` cannot be placed on a log axis and are ignored.

use std::path::Path;

use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, VPos};

use super::canvas::{
    box_slot, draw_axes, draw_box, draw_no_data, draw_separators, draw_title, draw_y_ticks,
    plot_rect, render_png, Frame, Metrics, Root, SUBTLE_TEXT_COLOR, TEXT_COLOR,
};
use super::stats::{box_stats, percentile};
use super::text::TextLayer;
use super::PlotError;

/// One latency distribution, e.g. one pipeline stage.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct LatencySeries {
    /// Name shown under the box, e.g. "skeletonize".
    pub label: String,
    /// Latencies in milliseconds; values that are not finite or not `> 0` are ignored.
    pub values_ms: Vec<f64>,
}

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
    use super::super::canvas::box_fill_color;
    use super::super::test_util::{count, dark_pixels_in_rows, decode};
    use super::*;

    #[test]
    fn latency_labels() {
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
