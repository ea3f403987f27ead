//! `dlograsp profile RECORDING [--out DIR]`: the latency profile of a recording of the process
//! graph (see `dlo_recorder::profile` for the stages): a table on stdout, `latency.csv` and
//! `latency.png` in DIR (default: the recording's folder).
//!
//! A damaged recording (a killed recorder, a cut copy, a corrupt byte) is profiled from the
//! messages read before the damage, with one warning line naming the file and the byte offset.

use std::path::{Path, PathBuf};

use anyhow::Context;
use dlo_recorder::{Profile, Recording};

use crate::plots::{latency_png, LatencySeries};

/// Size of `latency.png` in pixels for `n` stages: 1200 × 700, wider beyond seven stages so
/// that the figures under each box do not run into each other.
pub fn png_size(n: usize) -> (u32, u32) {
    ((n as u32).saturating_mul(165).max(1200), 700)
}

/// What [`run`] computed and wrote.
#[derive(Debug)]
pub struct ProfileReport {
    /// The profile.
    pub profile: Profile,
    /// Messages read from the recording.
    pub messages: usize,
    /// `warning: …` when the recording is damaged.
    pub warning: Option<String>,
    /// The CSV written.
    pub csv: PathBuf,
    /// The PNG written.
    pub png: PathBuf,
}

impl ProfileReport {
    /// Prints the warning (stderr), the table, the notes and the files written (stdout).
    pub fn print(&self) {
        if let Some(warning) = &self.warning {
            eprintln!("{warning}");
        }
        print!("{}", self.profile.markdown_table());
        if self.profile.rows.is_empty() {
            println!("(no latency samples in {} messages)", self.messages);
        }
        for note in &self.profile.notes {
            println!("note: {note}");
        }
        println!("wrote {} and {}", self.csv.display(), self.png.display());
    }
}

/// Reads `recording`, profiles it and writes `latency.csv` and `latency.png` into `out_dir`
/// (created if missing; default: the recording's folder).
pub fn run(recording: &Path, out_dir: Option<&Path>) -> anyhow::Result<ProfileReport> {
    let read = Recording::open(recording)?;
    let warning = read.damage.as_ref().map(|damage| {
        format!(
            "warning: {damage}; profiling the {} messages read before it",
            read.messages.len()
        )
    });
    let profile = Profile::from_recording(&read)?;

    let dir = match out_dir {
        Some(dir) => dir.to_path_buf(),
        None => match recording.parent() {
            Some(parent) if !parent.as_os_str().is_empty() => parent.to_path_buf(),
            _ => PathBuf::from("."),
        },
    };
    std::fs::create_dir_all(&dir)
        .with_context(|| format!("{}: cannot create the output folder", dir.display()))?;
    let csv = dir.join("latency.csv");
    profile.write_csv(&csv)?;
    let png = dir.join("latency.png");
    let series: Vec<LatencySeries> = profile
        .samples
        .iter()
        .map(|s| LatencySeries {
            label: s.stage.clone(),
            values_ms: s.values_ms.clone(),
        })
        .collect();
    let name = recording.file_name().map_or_else(
        || recording.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    );
    latency_png(
        &png,
        &format!("Stage latency: {name}"),
        &series,
        png_size(series.len()),
    )?;
    Ok(ProfileReport {
        profile,
        messages: read.messages.len(),
        warning,
        csv,
        png,
    })
}
