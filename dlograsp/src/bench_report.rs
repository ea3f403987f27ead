//! The report folder of `dlograsp bench`:
//! - `summary.md` — the headline figures per configuration beside the thesis' own, readable in a
//!   minute; then the tables;
//! - `table.md` — grasp success per DLO × texture laid out like the thesis' Table 5.1, one table per
//!   configuration and the thesis' beside them;
//! - `reconstruction_error.png` — box plots like Fig. 5.5: the per-episode median reconstruction
//!   error per DLO × texture, one box per configuration;
//! - `grasp_error.png` — box plots like Fig. 5.6: the grasp-point error x / y / z / norm;
//! - `episodes.csv`, `episodes.json` — every episode's figures.
//!
//! Medians across episodes are taken over the episodes that produced a spline; stopped episodes
//! count as failed grasps and are listed with their reason.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

use anyhow::Context;
use dlo_capture::write_atomic;
use dlo_core::metrics::quantile;
use hsr_sim::{DloKind, Perception, Texture};

use crate::bench::{BenchOptions, EpisodeRecord};
use crate::plots::{box_plot_png, BoxGroup, BoxPlot, BoxSeries};

/// The thesis' Table 5.1: successes of six trials per DLO × texture (`None`: not run).
pub const THESIS_TABLE: [[Option<u32>; 3]; 3] = [
    [Some(4), Some(4), Some(5)],
    [Some(2), Some(5), None],
    [Some(2), Some(5), None],
];

/// The thesis' headline figures (real robot, 42 trials).
pub const THESIS_FIGURES: &str =
    "grasp success 27/42 (64 %); median reconstruction error 15–22 mm; \
     grasp-point z error median ≈ 16 mm, x/y median ≤ 5 mm; Tube and Double-Tube on the tablecloth \
     not run (no detection)";

fn median(mut v: Vec<f64>) -> f64 {
    v.retain(|x| x.is_finite());
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    quantile(&v, 0.5)
}

fn pct(k: usize, n: usize) -> String {
    if n == 0 {
        "—".into()
    } else {
        format!("{k} / {n} ({:.0} %)", 100.0 * k as f64 / n as f64)
    }
}

/// Headline figures of one configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct Headline {
    /// Configuration.
    pub config: String,
    /// Episodes.
    pub episodes: usize,
    /// Successful grasps.
    pub successes: usize,
    /// Median of the per-episode median errors (mm).
    pub median_error_mm: f64,
    /// Median |z| grasp-point error (mm).
    pub median_abs_z_mm: f64,
    /// Median grasp-point error norm (mm).
    pub median_grasp_norm_mm: f64,
    /// Median coverage.
    pub median_coverage: f64,
    /// Median length ratio.
    pub median_length_ratio: f64,
    /// Median compute time per episode (ms).
    pub median_compute_ms: f64,
}

impl Headline {
    /// One line for the terminal.
    pub fn one_line(&self) -> String {
        format!(
            "{:8} grasp success {:2}/{}  median error {:5.1} mm  median |z| grasp error {:4.1} mm  coverage {:5.1} %  length ratio {:.3}",
            self.config,
            self.successes,
            self.episodes,
            self.median_error_mm,
            self.median_abs_z_mm,
            self.median_coverage * 100.0,
            self.median_length_ratio
        )
    }
}

/// What `bench` and `demo` print: one line per configuration, the thesis' figures, the report.
pub fn terminal_summary(records: &[EpisodeRecord], out: &Path) -> String {
    let mut s = String::new();
    for h in headlines(records) {
        let _ = writeln!(s, "  {}", h.one_line());
    }
    let _ = writeln!(s, "  thesis, real HSR: {THESIS_FIGURES}");
    let _ = write!(s, "  report: {}", out.join("summary.md").display());
    s
}

/// The headline figures of every configuration in `records`, in first-seen order.
pub fn headlines(records: &[EpisodeRecord]) -> Vec<Headline> {
    configs(records)
        .into_iter()
        .map(|c| {
            let rs: Vec<&EpisodeRecord> = records.iter().filter(|r| r.config == c).collect();
            Headline {
                episodes: rs.len(),
                successes: rs.iter().filter(|r| r.success).count(),
                median_error_mm: median(
                    rs.iter().filter_map(|r| r.error_mm.map(|e| e[2])).collect(),
                ),
                median_abs_z_mm: median(
                    rs.iter()
                        .filter_map(|r| r.grasp_error_mm.map(|g| g[2].abs()))
                        .collect(),
                ),
                median_grasp_norm_mm: median(
                    rs.iter()
                        .filter_map(|r| r.grasp_error_mm.map(|g| g[3]))
                        .collect(),
                ),
                median_coverage: median(rs.iter().filter_map(|r| r.coverage).collect()),
                median_length_ratio: median(rs.iter().filter_map(|r| r.length_ratio).collect()),
                median_compute_ms: median(rs.iter().map(|r| r.compute_ms).collect()),
                config: c,
            }
        })
        .collect()
}

fn configs(records: &[EpisodeRecord]) -> Vec<String> {
    let mut out: Vec<String> = Vec::new();
    for r in records {
        if !out.contains(&r.config) {
            out.push(r.config.clone());
        }
    }
    out
}

/// Table 5.1 of one configuration (markdown).
pub fn success_table(records: &[EpisodeRecord], config: &str) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "| {config} | Black | Wood | Tablecloth | Total |");
    let _ = writeln!(s, "|---|---|---|---|---|");
    let cell = |dlo: Option<DloKind>, tex: Option<Texture>| {
        let rs: Vec<&EpisodeRecord> = records
            .iter()
            .filter(|r| {
                r.config == config
                    && dlo.is_none_or(|d| r.dlo == d.name())
                    && tex.is_none_or(|t| r.texture == t.name())
            })
            .collect();
        pct(rs.iter().filter(|r| r.success).count(), rs.len())
    };
    for dlo in DloKind::ALL {
        let row: Vec<String> = Texture::ALL
            .iter()
            .map(|t| cell(Some(dlo), Some(*t)))
            .collect();
        let _ = writeln!(
            s,
            "| {} | {} | {} |",
            dlo.title(),
            row.join(" | "),
            cell(Some(dlo), None)
        );
    }
    let row: Vec<String> = Texture::ALL.iter().map(|t| cell(None, Some(*t))).collect();
    let _ = writeln!(
        s,
        "| Overall | {} | {} |",
        row.join(" | "),
        cell(None, None)
    );
    s
}

/// The thesis' Table 5.1 (markdown).
pub fn thesis_table() -> String {
    let mut s = String::from(
        "| thesis (real HSR) | Black | Wood | Tablecloth | Total |\n|---|---|---|---|---|\n",
    );
    let mut col = [(0u32, 0u32); 3];
    let (mut all_k, mut all_n) = (0, 0);
    for (d, dlo) in DloKind::ALL.iter().enumerate() {
        let (mut k, mut n) = (0, 0);
        let cells: Vec<String> = (0..3)
            .map(|t| match THESIS_TABLE[d][t] {
                Some(v) => {
                    k += v;
                    n += 6;
                    col[t].0 += v;
                    col[t].1 += 6;
                    pct(v as usize, 6)
                }
                None => "—".into(),
            })
            .collect();
        all_k += k;
        all_n += n;
        let _ = writeln!(
            s,
            "| {} | {} | {} |",
            dlo.title(),
            cells.join(" | "),
            pct(k as usize, n as usize)
        );
    }
    let cells: Vec<String> = col
        .iter()
        .map(|(k, n)| pct(*k as usize, *n as usize))
        .collect();
    let _ = writeln!(
        s,
        "| Overall | {} | {} |",
        cells.join(" | "),
        pct(all_k as usize, all_n as usize)
    );
    s
}

fn csv(records: &[EpisodeRecord]) -> String {
    let mut s = String::from(
        "config,scene,dlo,texture,layout,seed,outcome,success,error_min_mm,error_q25_mm,error_median_mm,\
         error_q75_mm,error_max_mm,coverage,length_ratio,grasp_dx_mm,grasp_dy_mm,grasp_dz_mm,grasp_norm_mm,\
         tip_height_mm,matched_strand,compute_ms,offset_x_mm,offset_y_mm,offset_z_mm,shape_error_median_mm,\
         shape_coverage,rigid_error_median_mm,rigid_coverage,rigid_rotation_deg,rigid_tilt_deg,\
         planned_grasp_dx_mm,planned_grasp_dy_mm,planned_grasp_dz_mm,planned_grasp_norm_mm,radius_mm,\
         surface_lift_mm,stopped\n",
    );
    let f = |v: Option<f64>| v.map_or(String::new(), |v| format!("{v:.4}"));
    for r in records {
        let e = r.error_mm.map_or([None; 5], |e| e.map(Some));
        let g = r.grasp_error_mm.map_or([None; 4], |g| g.map(Some));
        let o = r.offset_mm.map_or([None; 3], |o| o.map(Some));
        let p = r.planned_grasp_error_mm.map_or([None; 4], |g| g.map(Some));
        let _ = writeln!(
            s,
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{:.3},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            csv_field(&r.config),
            csv_field(&r.scene),
            csv_field(&r.dlo),
            csv_field(&r.texture),
            csv_field(&r.layout),
            r.seed,
            csv_field(&r.outcome),
            r.success,
            f(e[0]),
            f(e[1]),
            f(e[2]),
            f(e[3]),
            f(e[4]),
            f(r.coverage),
            f(r.length_ratio),
            f(g[0]),
            f(g[1]),
            f(g[2]),
            f(g[3]),
            f(r.tip_height_mm),
            r.matched_strand,
            r.compute_ms,
            f(o[0]),
            f(o[1]),
            f(o[2]),
            f(r.shape_error_mm),
            f(r.shape_coverage),
            f(r.rigid_error_mm),
            f(r.rigid_coverage),
            f(r.rigid_rotation_deg),
            f(r.rigid_tilt_deg),
            f(p[0]),
            f(p[1]),
            f(p[2]),
            f(p[3]),
            f(r.radius_mm),
            f(r.surface_lift_mm),
            csv_field(r.stopped.as_deref().unwrap_or("")),
        );
    }
    s
}

/// One CSV field as RFC 4180 writes it: quoted where it holds a comma, a quote or a line break
/// (a configuration with overrides, `default,grasp.descent.surface_sigma_m=0`, holds a comma),
/// its quotes doubled. Written here rather than with the `csv` crate: this one table is the
/// only CSV the project writes.
fn csv_field(v: &str) -> String {
    if v.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", v.replace('"', "\"\""))
    } else {
        v.to_string()
    }
}

/// The median over episodes of the reconstruction error after the initialisation and after
/// each cycle, per configuration. A configuration's stages are those of its usual episode (the
/// most common count; a recovery view after the last cycle is left out), over the episodes that
/// reached them all, so that every column has the same episodes.
pub fn stage_error_table(records: &[EpisodeRecord]) -> String {
    let names = configs(records);
    let usual = |c: &str| {
        let mut counts: BTreeMap<usize, usize> = BTreeMap::new();
        for r in records.iter().filter(|r| r.config == c) {
            *counts.entry(r.stage_error_mm.len()).or_insert(0) += 1;
        }
        // The most common count; the larger one on a tie.
        counts
            .into_iter()
            .filter(|&(n, _)| n > 0)
            .max_by_key(|&(n, k)| (k, n))
            .map_or(0, |(n, _)| n)
    };
    let widest = names.iter().map(|c| usual(c)).max().unwrap_or(0);
    // the estimate after the felt surface, where a configuration holds it
    let felt = |c: &str| {
        records
            .iter()
            .any(|r| r.config == c && r.surface_lift_mm.is_some())
    };
    let any_felt = names.iter().any(|c| felt(c));
    let mut s = String::from("| configuration | episodes |");
    for k in 0..widest {
        let _ = if k == 0 {
            write!(s, " initial |")
        } else {
            write!(s, " cycle {k} |")
        };
    }
    if any_felt {
        s.push_str(" after the contact |");
    }
    s.push_str("\n|---|---|");
    s.push_str(&"---|".repeat(widest + usize::from(any_felt)));
    s.push('\n');
    for c in &names {
        let stages = usual(c);
        let full: Vec<&EpisodeRecord> = records
            .iter()
            .filter(|r| &r.config == c && r.stage_error_mm.len() >= stages)
            .collect();
        let _ = write!(s, "| {c} | {} |", full.len());
        for k in 0..widest {
            if k < stages {
                let m = median(full.iter().map(|r| r.stage_error_mm[k]).collect());
                let _ = write!(s, " {m:.1} |");
            } else {
                s.push_str(" |");
            }
        }
        if any_felt {
            // the final estimate: after the contact where it was felt, else the last cycle's
            let finals: Vec<f64> = full
                .iter()
                .filter_map(|r| r.error_mm.map(|e| e[2]))
                .collect();
            if felt(c) && !finals.is_empty() {
                let _ = write!(s, " {:.1} |", median(finals));
            } else {
                s.push_str(" |");
            }
        }
        s.push('\n');
    }
    s
}

/// Per configuration, over the episodes with an estimate: the median error and coverage, the
/// same with the translation (`offset_mm`) and with the rigid motion common to each whole
/// estimate taken out, the translation's medians signed per axis and of its |z|, and the
/// rotation's median angle and tilt of the world's z axis.
pub fn common_offset_table(records: &[EpisodeRecord]) -> String {
    let mut s = String::from(
        "| configuration | episodes | median error | offset removed | rigid motion removed | median coverage | offset removed | rigid motion removed | median offset x, y, z | median \\|offset z\\| | median rotation | median tilt |\n|---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for c in configs(records) {
        let with: Vec<&EpisodeRecord> = records
            .iter()
            .filter(|r| r.config == c && r.offset_mm.is_some() && r.shape_error_mm.is_some())
            .collect();
        if with.is_empty() {
            continue;
        }
        let m = |f: fn(&EpisodeRecord) -> Option<f64>| {
            median(with.iter().filter_map(|r| f(r)).collect())
        };
        let axis = |k: usize| median(with.iter().filter_map(|r| Some(r.offset_mm?[k])).collect());
        let _ = writeln!(
            s,
            "| {c} | {} | {:.1} mm | {:.1} mm | {:.1} mm | {:.1} % | {:.1} % | {:.1} % | {:.1}, {:.1}, {:.1} mm | {:.1} mm | {:.2}° | {:.2}° |",
            with.len(),
            m(|r| r.error_mm.map(|e| e[2])),
            m(|r| r.shape_error_mm),
            m(|r| r.rigid_error_mm),
            m(|r| r.coverage) * 100.0,
            m(|r| r.shape_coverage) * 100.0,
            m(|r| r.rigid_coverage) * 100.0,
            axis(0),
            axis(1),
            axis(2),
            m(|r| r.offset_mm.map(|o| o[2].abs())),
            m(|r| r.rigid_rotation_deg),
            m(|r| r.rigid_tilt_deg),
        );
    }
    s
}

/// Writes the report folder (see the module docs).
pub fn write(out: &Path, records: &[EpisodeRecord], opts: &BenchOptions) -> anyhow::Result<()> {
    let names = configs(records);
    let heads = headlines(records);
    write_atomic(&out.join("episodes.csv"), csv(records).as_bytes())?;
    let mut json = serde_json::to_vec_pretty(records).context("episodes.json")?;
    json.push(b'\n');
    write_atomic(&out.join("episodes.json"), &json)?;

    // Table 5.1.
    let mut tables =
        String::from("# Grasp success per DLO × texture (layout of the thesis' Table 5.1)\n\n");
    for c in &names {
        tables.push_str(&success_table(records, c));
        tables.push('\n');
    }
    tables.push_str(&thesis_table());
    write_atomic(&out.join("table.md"), tables.as_bytes())?;

    // Fig. 5.5: per-condition reconstruction error.
    let mut groups = Vec::new();
    for dlo in DloKind::ALL {
        for tex in Texture::ALL {
            groups.push(BoxGroup {
                label: format!("{} / {}", dlo.title(), tex.title()),
                boxes: names
                    .iter()
                    .map(|c| BoxSeries {
                        label: c.clone(),
                        values: records
                            .iter()
                            .filter(|r| {
                                &r.config == c && r.dlo == dlo.name() && r.texture == tex.name()
                            })
                            .filter_map(|r| r.error_mm.map(|e| e[2]))
                            .collect(),
                    })
                    .collect(),
            });
        }
    }
    let legend: Vec<&str> = names.iter().map(String::as_str).collect();
    box_plot_png(
        &out.join("reconstruction_error.png"),
        &BoxPlot {
            title: "Reconstruction error per episode (median over 1-mm samples), per DLO / texture",
            y_label: "error (mm)",
            groups: &groups,
            legend: &legend,
            reference_line: Some((3.0, "target 3 mm")),
        },
        (1400, 700),
    )?;
    // Fig. 5.6: grasp-point error per axis.
    let axes = ["x", "y", "z", "norm"];
    let groups: Vec<BoxGroup> = axes
        .iter()
        .enumerate()
        .map(|(a, name)| BoxGroup {
            label: (*name).to_string(),
            boxes: names
                .iter()
                .map(|c| BoxSeries {
                    label: c.clone(),
                    values: records
                        .iter()
                        .filter(|r| &r.config == c)
                        .filter_map(|r| r.grasp_error_mm.map(|g| g[a]))
                        .collect(),
                })
                .collect(),
        })
        .collect();
    box_plot_png(
        &out.join("grasp_error.png"),
        &BoxPlot {
            title: "Grasp-point error (reference − estimate), all episodes",
            y_label: "error (mm)",
            groups: &groups,
            legend: &legend,
            reference_line: None,
        },
        (1000, 650),
    )?;

    // summary.md
    let mut s = String::new();
    let _ = writeln!(s, "# Simulated benchmark: the thesis' 54-scene matrix\n");
    let _ = writeln!(
        s,
        "{} scenes (3 DLOs × 3 textures × 6 configurations, seed {}), perception {}, robot {}, {} worker(s).\n",
        records.len() / names.len().max(1),
        opts.seed,
        match opts.settings.perception {
            Perception::Exact => "exact",
            Perception::Modelled => "modelled per DLO and texture",
            Perception::ModelledDepth { .. } => "modelled, depth errors changed",
            Perception::ModelledSimple => "modelled per DLO and texture (before issue 12)",
            Perception::Custom(_) => "custom",
        },
        robot_line(&opts.settings.robot),
        opts.jobs
    );
    let _ = writeln!(
        s,
        "| configuration | grasp success | median error | median abs z grasp error | median grasp error | median coverage | median length ratio | compute per episode |"
    );
    let _ = writeln!(s, "|---|---|---|---|---|---|---|---|");
    for h in &heads {
        let _ = writeln!(
            s,
            "| {} | {} | {:.1} mm | {:.1} mm | {:.1} mm | {:.1} % | {:.3} | {:.0} ms |",
            h.config,
            pct(h.successes, h.episodes),
            h.median_error_mm,
            h.median_abs_z_mm,
            h.median_grasp_norm_mm,
            h.median_coverage * 100.0,
            h.median_length_ratio,
            h.median_compute_ms
        );
    }
    let _ = writeln!(
        s,
        "| thesis, real HSR | 27 / 42 (64 %) | 15–22 mm | ≈ 16 mm | a few cm | — | — | — |\n"
    );
    let _ = writeln!(s, "The thesis: {THESIS_FIGURES}.\n");
    let _ = writeln!(s, "Targets for `default`: ≥ 95 % success, median error ≤ 3 mm, median |z| ≤ 2 mm, coverage ≥ 90 %, the error after each cycle no worse than after the one before.\n");
    let _ = writeln!(s, "## Median reconstruction error after each stage (mm)\n");
    let _ = writeln!(s, "{}", stage_error_table(records));
    let _ = writeln!(s, "## The error common to the whole estimate\n");
    let _ = writeln!(s, "The translation that brings each final estimate closest to the truth (`offset_mm`, reference − estimate) is what a bias shared by every view's pose does: it moves the reconstruction without changing any image. What is left once it is taken out is the shape's error; with the common rigid motion taken out (a rotation too: a yaw drift before the first view, a hand–eye rotation shared by views that look alike), what is left is what no motion of the whole estimate explains. The tilt is how far that rotation tilts the world's z axis (the part a level table holds); the rest turns about z. Errors and coverage are medians over the episodes with an estimate; the offset along a nearly straight DLO is not determined, so its length is not given.\n");
    let _ = writeln!(s, "{}", common_offset_table(records));
    let _ = writeln!(s, "## Grasp success (Table 5.1 layout)\n");
    for c in &names {
        let _ = writeln!(s, "{}", success_table(records, c));
    }
    let _ = writeln!(s, "{}", thesis_table());
    let _ = writeln!(s, "## Median reconstruction error per DLO × texture (mm)\n");
    let _ = writeln!(s, "| DLO / texture | {} |", names.join(" | "));
    let _ = writeln!(
        s,
        "|---|{}|",
        names.iter().map(|_| "---").collect::<Vec<_>>().join("|")
    );
    for dlo in DloKind::ALL {
        for tex in Texture::ALL {
            let cells: Vec<String> = names
                .iter()
                .map(|c| {
                    let rs: Vec<&EpisodeRecord> = records
                        .iter()
                        .filter(|r| {
                            &r.config == c && r.dlo == dlo.name() && r.texture == tex.name()
                        })
                        .collect();
                    let m = median(rs.iter().filter_map(|r| r.error_mm.map(|e| e[2])).collect());
                    let cov = median(rs.iter().filter_map(|r| r.coverage).collect());
                    format!("{m:.1} (cov {:.0} %)", cov * 100.0)
                })
                .collect();
            let _ = writeln!(
                s,
                "| {} / {} | {} |",
                dlo.title(),
                tex.title(),
                cells.join(" | ")
            );
        }
    }
    let _ = writeln!(s, "\n## Outcomes\n");
    for c in &names {
        let mut counts: BTreeMap<&str, usize> = BTreeMap::new();
        for r in records.iter().filter(|r| &r.config == c) {
            *counts.entry(r.outcome.as_str()).or_insert(0) += 1;
        }
        let list: Vec<String> = counts.iter().map(|(k, v)| format!("{k} {v}")).collect();
        let _ = writeln!(s, "- `{c}`: {}", list.join(", "));
        for r in records.iter().filter(|r| &r.config == c) {
            if let Some(why) = &r.stopped {
                let _ = writeln!(s, "  - {} stopped at {why}", r.scene);
            }
        }
    }
    let _ = writeln!(
        s,
        "\n## Time per stage (median per episode, ms; this machine)\n"
    );
    let stages = [
        "render",
        "perceive",
        "prepare",
        "initialise",
        "refine",
        "grasp",
    ];
    let _ = writeln!(
        s,
        "| configuration | {} | method total |",
        stages.join(" | ")
    );
    let _ = writeln!(
        s,
        "|---|{}---|",
        stages.iter().map(|_| "---|").collect::<String>()
    );
    for c in &names {
        let rs: Vec<&EpisodeRecord> = records.iter().filter(|r| &r.config == c).collect();
        let cells: Vec<String> = stages
            .iter()
            .map(|st| {
                format!(
                    "{:.1}",
                    median(
                        rs.iter()
                            .filter_map(|r| r.stage_ms.get(*st).copied())
                            .collect()
                    )
                )
            })
            .collect();
        let _ = writeln!(
            s,
            "| {c} | {} | {:.1} |",
            cells.join(" | "),
            median(rs.iter().map(|r| r.compute_ms).collect())
        );
    }
    let _ = writeln!(
        s,
        "\nFigures: `reconstruction_error.png` (Fig. 5.5 layout), `grasp_error.png` (Fig. 5.6 layout). \
         Every episode: `episodes.csv`, `episodes.json`{}.",
        if opts.export { "; capture folders under `episodes/`" } else { "" }
    );
    write_atomic(&out.join("summary.md"), s.as_bytes())?;
    Ok(())
}

/// The robot model's error sources in one line of the report.
fn robot_line(r: &hsr_sim::robot::RobotSpec) -> String {
    let mut parts = Vec::new();
    if r.drift_translation_per_m > 0.0 || r.drift_yaw_per_m > 0.0 {
        parts.push(format!(
            "drift {:.1} %/m + {:.2}°/m",
            r.drift_translation_per_m * 100.0,
            r.drift_yaw_per_m.to_degrees()
        ));
    }
    if !r.arm_field.is_off() {
        parts.push(format!(
            "arm field {:.1} mm / {:.2}° (ℓ {:.2} m)",
            r.arm_field.sigma_m * 1e3,
            r.arm_field.sigma_rad.to_degrees(),
            r.arm_field.length_m
        ));
    }
    if r.arm_sigma_m > 0.0 || r.arm_sigma_rad > 0.0 {
        parts.push(format!(
            "arm {:.1} mm / {:.2}° per report",
            r.arm_sigma_m * 1e3,
            r.arm_sigma_rad.to_degrees()
        ));
    }
    let c = r.camera;
    if c.extrinsic_sigma_m > 0.0 || c.extrinsic_sigma_rad > 0.0 {
        parts.push(format!(
            "hand–eye {:.1} mm / {:.2}°",
            c.extrinsic_sigma_m * 1e3,
            c.extrinsic_sigma_rad.to_degrees()
        ));
    }
    if c.focal_sigma_rel > 0.0 || c.principal_sigma_px > 0.0 {
        parts.push(format!(
            "intrinsics {:.1} % / {:.1} px",
            c.focal_sigma_rel * 100.0,
            c.principal_sigma_px
        ));
    }
    if r.skew.residual > 0.0 {
        parts.push(format!(
            "skew {:.0} % left, τ {:.0} ms, stamp +{:.0} ms",
            r.skew.residual * 100.0,
            r.skew.settle_tau_s * 1e3,
            r.skew.stamp_latency_s * 1e3
        ));
    }
    if parts.is_empty() {
        "exact (no pose or camera error)".into()
    } else {
        parts.join(", ")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn record(config: &str, stage_error_mm: &[f64]) -> EpisodeRecord {
        EpisodeRecord {
            config: config.into(),
            scene: "cable-black-arc-s1".into(),
            dlo: "cable".into(),
            texture: "black".into(),
            layout: "arc".into(),
            seed: 1,
            outcome: "success".into(),
            success: true,
            stopped: None,
            error_mm: None,
            stage_error_mm: stage_error_mm.to_vec(),
            coverage: None,
            offset_mm: None,
            shape_error_mm: None,
            shape_coverage: None,
            rigid_error_mm: None,
            rigid_coverage: None,
            rigid_rotation_deg: None,
            rigid_tilt_deg: None,
            length_ratio: None,
            grasp_error_mm: None,
            planned_grasp_error_mm: None,
            tip_height_mm: None,
            descent_mm: None,
            contact_force_n: None,
            radius_mm: None,
            surface_lift_mm: None,
            matched_strand: 0,
            compute_ms: 0.0,
            stage_ms: BTreeMap::new(),
        }
    }

    /// The fields of one CSV line as RFC 4180 reads them.
    fn read_csv_line(line: &str) -> Vec<String> {
        let (mut fields, mut field, mut quoted) = (Vec::new(), String::new(), false);
        let mut chars = line.chars().peekable();
        while let Some(c) = chars.next() {
            match (c, quoted) {
                ('"', true) if chars.peek() == Some(&'"') => {
                    field.push('"');
                    chars.next();
                }
                ('"', _) => quoted = !quoted,
                (',', false) => fields.push(std::mem::take(&mut field)),
                (c, _) => field.push(c),
            }
        }
        fields.push(field);
        fields
    }

    #[test]
    fn every_csv_row_has_the_headers_columns_and_its_text_comes_back_whole() {
        let config = "default,grasp.descent.surface_sigma_m=0";
        let stopped = "view 2: \"no mask\", skipped";
        let records = [
            EpisodeRecord {
                stopped: Some(stopped.into()),
                error_mm: Some([1.0, 2.0, 3.0, 4.0, 5.0]),
                planned_grasp_error_mm: Some([0.5, -0.5, 7.25, 7.3]),
                radius_mm: Some(3.46),
                surface_lift_mm: Some(-5.5),
                ..record(config, &[])
            },
            record("thesis", &[]),
        ];
        let text = csv(&records);
        let mut lines = text.lines();
        let header = read_csv_line(lines.next().unwrap());
        let rows: Vec<Vec<String>> = lines.map(read_csv_line).collect();
        assert_eq!(rows.len(), 2);
        for row in &rows {
            assert_eq!(row.len(), header.len(), "{row:?}");
        }
        let col = |row: &[String], name: &str| {
            let i = header.iter().position(|h| h == name).unwrap();
            row[i].clone()
        };
        assert_eq!(col(&rows[0], "config"), config);
        assert_eq!(col(&rows[0], "stopped"), stopped);
        assert_eq!(col(&rows[0], "error_median_mm"), "3.0000");
        assert_eq!(col(&rows[0], "planned_grasp_dz_mm"), "7.2500");
        assert_eq!(col(&rows[0], "radius_mm"), "3.4600");
        assert_eq!(col(&rows[0], "surface_lift_mm"), "-5.5000");
        assert_eq!(col(&rows[1], "config"), "thesis");
        assert_eq!(col(&rows[1], "radius_mm"), "");
    }

    #[test]
    fn the_offset_table_takes_the_medians_over_the_episodes_with_an_estimate() {
        let with = |error: f64, offset: [f64; 3], shape: f64, coverage: f64| EpisodeRecord {
            error_mm: Some([0.0, 0.0, error, 0.0, 0.0]),
            coverage: Some(coverage),
            offset_mm: Some(offset),
            shape_error_mm: Some(shape),
            shape_coverage: Some(0.9),
            rigid_error_mm: Some(shape / 2.0),
            rigid_coverage: Some(0.95),
            rigid_rotation_deg: Some(offset[0] / 10.0),
            rigid_tilt_deg: Some(offset[0] / 20.0),
            ..record("a", &[])
        };
        let records = [
            with(10.0, [1.0, -2.0, 6.0], 2.0, 0.1),
            with(12.0, [3.0, 2.0, -8.0], 3.0, 0.3),
            with(8.0, [0.0, 0.0, 3.0], 1.0, 0.2),
            // stopped before an estimate: not counted
            record("a", &[]),
        ];
        let table = common_offset_table(&records);
        let lines: Vec<&str> = table.lines().collect();
        assert_eq!(lines.len(), 3, "{table}");
        assert_eq!(
            lines[2],
            "| a | 3 | 10.0 mm | 2.0 mm | 1.0 mm | 20.0 % | 90.0 % | 95.0 % | 1.0, 0.0, 3.0 mm | 6.0 mm | 0.10° | 0.05° |"
        );
    }

    #[test]
    fn the_stage_table_takes_the_medians_over_the_episodes_that_reached_every_stage() {
        let records = [
            record("a", &[1.0, 2.0, 3.0]),
            record("a", &[3.0, 4.0, 5.0]),
            record("a", &[5.0, 6.0, 7.0]),
            // A recovery view after the last cycle: its extra stage is left out.
            record("a", &[7.0, 8.0, 9.0, 100.0]),
            // Stopped after the initialisation: not in the columns' episodes.
            record("a", &[50.0]),
            record("b", &[2.0, 1.0]),
            record("b", &[4.0, 3.0]),
        ];
        let table = stage_error_table(&records);
        let lines: Vec<&str> = table.lines().collect();
        assert_eq!(
            lines[0],
            "| configuration | episodes | initial | cycle 1 | cycle 2 |"
        );
        assert_eq!(lines[2], "| a | 4 | 4.0 | 5.0 | 6.0 |");
        assert_eq!(lines[3], "| b | 2 | 3.0 | 2.0 | |");
    }

    #[test]
    fn the_stage_table_adds_the_final_error_after_the_contact_where_one_was_felt() {
        let felt = |stages: &[f64], last: f64| EpisodeRecord {
            error_mm: Some([0.0, 0.0, last, 0.0, 0.0]),
            surface_lift_mm: Some(1.0),
            ..record("a", stages)
        };
        let plain = |stages: &[f64]| EpisodeRecord {
            error_mm: Some([0.0, 0.0, stages[stages.len() - 1], 0.0, 0.0]),
            ..record("b", stages)
        };
        let records = [
            felt(&[9.0, 8.0], 2.0),
            felt(&[7.0, 6.0], 4.0),
            // no contact in this one: its final estimate is its last cycle's
            EpisodeRecord {
                error_mm: Some([0.0, 0.0, 6.0, 0.0, 0.0]),
                ..record("a", &[8.0, 6.0])
            },
            plain(&[5.0, 4.0]),
        ];
        let table = stage_error_table(&records);
        let lines: Vec<&str> = table.lines().collect();
        assert_eq!(
            lines[0],
            "| configuration | episodes | initial | cycle 1 | after the contact |"
        );
        assert_eq!(lines[1], "|---|---|---|---|---|");
        assert_eq!(lines[2], "| a | 3 | 8.0 | 6.0 | 4.0 |");
        assert_eq!(lines[3], "| b | 1 | 5.0 | 4.0 | |");
    }
}
