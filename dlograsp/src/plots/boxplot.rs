//! Grouped box plots in the layout of the thesis' Figs. 5.5 and 5.6 (Section 5.6): one group of
//! boxes per condition (e.g. "Cable / Black", or the grasp-error components x, y, z and the norm),
//! with one box per configuration inside each group so that configurations can be compared side
//! by side. Box `j` of every group gets colour `j` and the legend entry `j`.
//!
//! The drawing rules (box, whiskers, `n` labels, y axis, empty input) are in the [`plots`](super)
//! module docs.

use std::path::Path;

use plotters::element::DashedPathElement;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, VPos};

use super::canvas::{
    box_color, box_fill_color, box_slot, draw_axes, draw_box, draw_no_data, draw_separators,
    draw_title, draw_y_ticks, format_tick, nice_ticks, plot_rect, render_png, Frame, Metrics, Root,
    REFERENCE_COLOR, SUBTLE_TEXT_COLOR, TEXT_COLOR,
};
use super::stats::box_stats;
use super::text::TextLayer;
use super::PlotError;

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

#[cfg(test)]
mod tests {
    use super::super::test_util::{count, dark_pixels_in_rows, decode};
    use super::*;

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
}
