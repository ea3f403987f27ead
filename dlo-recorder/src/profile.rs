//! The latency profile of a recording: how long each stage of the pipeline took, from the stamps
//! the messages carry (a recording alone yields the latency profile of every stage).
//!
//! # Stages
//!
//! * `capture→mask`: a mask's `stamp_ns − source_stamp_ns` (camera capture to finished mask).
//!   Skeletons travel on the same service; when present they get their own row,
//!   `capture→skeleton`.
//! * `mask→spline`: a spline state's `stamp_ns` minus the stamp of the mask (or skeleton) of the
//!   frame it answers (`answers_frame`). If several masks of that frame
//!   exist, the latest one stamped no later than the spline counts: the optimiser could not have
//!   started before its last input.
//! * `spline→command`: a motion command's `stamp_ns` minus the stamp of the spline state whose
//!   last frame id is the command's `frame_id` (the latest stamped no later than the command).
//!   Commands with `frame_id` 0 (not from a frame) are skipped.
//! * `cycle`: cycle events of phase [`CyclePhase::Cycle`], `end_ns − start_ns`; and one row per
//!   other phase that occurs (`capture`, `perceive`, `optimise`, `plan`, `move`, `grasp`,
//!   `safe-stop`), and, from the ONNX perception-worker, each model's inference (`depth
//!   inference`, `detector inference`, `sam2 encoder inference`, `sam2 decoder inference`) and
//!   the pre- and post-processing of a frame's models together (`perception pre/post`).
//!
//! Samples go into HDR histograms from 1 µs to 60 s with 3 significant digits, so every
//! percentile is exact to 0.1 % (it is the upper end of its histogram bucket). Samples that cannot
//! be formed (no matching input, a negative interval, a message that does not decode) are
//! counted in [`Profile::notes`] instead of being guessed.

use std::collections::HashMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use hdrhistogram::Histogram;
use shm_schema::services::{CYCLE_EVENTS, MASKS, MOTION_COMMANDS, SPLINE_STATES};
use shm_schema::{CycleEvent, CyclePhase, MaskHeader, MaskKind, MotionCommand, SplineState};

use crate::Recording;

/// Lowest latency the histograms tell apart, nanoseconds (1 µs).
pub const LOWEST_NS: u64 = 1_000;
/// Highest latency the histograms hold, nanoseconds (60 s); longer ones are clamped to it.
pub const HIGHEST_NS: u64 = 60_000_000_000;
/// Significant decimal digits of the histograms.
pub const SIGNIFICANT_DIGITS: u8 = 3;

/// Stage: camera capture to finished mask.
pub const CAPTURE_TO_MASK: &str = "capture→mask";
/// Stage: camera capture to finished skeleton.
pub const CAPTURE_TO_SKELETON: &str = "capture→skeleton";
/// Stage: mask to spline state.
pub const MASK_TO_SPLINE: &str = "mask→spline";
/// Stage: spline state to motion command.
pub const SPLINE_TO_COMMAND: &str = "spline→command";
/// Stage: one whole look-and-move cycle.
pub const CYCLE: &str = "cycle";

/// The row name of a cycle phase.
pub fn phase_stage(phase: CyclePhase) -> &'static str {
    match phase {
        CyclePhase::Capture => "capture",
        CyclePhase::Perceive => "perceive",
        CyclePhase::Optimise => "optimise",
        CyclePhase::Plan => "plan",
        CyclePhase::Move => "move",
        CyclePhase::Grasp => "grasp",
        CyclePhase::SafeStop => "safe-stop",
        CyclePhase::Cycle => CYCLE,
        CyclePhase::DepthInference => "depth inference",
        CyclePhase::DetectorInference => "detector inference",
        CyclePhase::EncoderInference => "sam2 encoder inference",
        CyclePhase::DecoderInference => "sam2 decoder inference",
        CyclePhase::PrePostProcessing => "perception pre/post",
    }
}

/// The statistics of one stage, nanoseconds.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ProfileRow {
    /// Stage name, e.g. `capture→mask`.
    pub stage: String,
    /// Number of samples.
    pub count: u64,
    /// Median.
    pub p50_ns: u64,
    /// 90th percentile.
    pub p90_ns: u64,
    /// 99th percentile.
    pub p99_ns: u64,
    /// Largest sample.
    pub max_ns: u64,
}

/// The raw samples of one stage, for plotting.
#[derive(Debug, Clone, PartialEq)]
pub struct StageSamples {
    /// Stage name.
    pub stage: String,
    /// Every sample in milliseconds, in file order.
    pub values_ms: Vec<f64>,
}

/// The latency profile of a recording.
#[derive(Debug, Clone, PartialEq)]
pub struct Profile {
    /// One row per stage with samples, pipeline stages first, then the cycle and its phases.
    pub rows: Vec<ProfileRow>,
    /// The samples of each row, in the same order.
    pub samples: Vec<StageSamples>,
    /// What could not be measured and why (missing inputs, negative intervals, undecodable
    /// messages), one line each.
    pub notes: Vec<String>,
}

/// Building or writing a profile failed.
#[derive(Debug, thiserror::Error)]
pub enum ProfileError {
    /// The HDR histogram refused its bounds (a build with changed constants): restore
    /// [`LOWEST_NS`], [`HIGHEST_NS`] and [`SIGNIFICANT_DIGITS`].
    #[error("cannot create a latency histogram ({LOWEST_NS} ns to {HIGHEST_NS} ns, {SIGNIFICANT_DIGITS} digits): {0}")]
    Histogram(String),
    /// The CSV file could not be written: check that the folder exists and is writable.
    #[error("{}: cannot write: {error}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating system's reason (in the message, not as a `source`, so that an error
        /// chain does not print it twice).
        error: std::io::Error,
    },
}

/// Samples of one stage, collected before they go into a histogram.
#[derive(Default)]
struct Collector {
    /// (stage, samples in ns), in row order.
    stages: Vec<(&'static str, Vec<u64>)>,
    notes: Vec<String>,
}

impl Collector {
    fn push(&mut self, stage: &'static str, value_ns: u64) {
        match self.stages.iter_mut().find(|(s, _)| *s == stage) {
            Some((_, values)) => values.push(value_ns),
            None => self.stages.push((stage, vec![value_ns])),
        }
    }

    fn note(&mut self, count: usize, what: impl FnOnce() -> String) {
        if count > 0 {
            self.notes.push(what());
        }
    }
}

/// The latest stamp in `stamps` that is `<= at`.
fn latest_at_or_before(stamps: &[u64], at: u64) -> Option<u64> {
    stamps.iter().copied().filter(|s| *s <= at).max()
}

/// Rank of a stage in the table: pipeline stages, the cycle, its phases in enum order.
fn stage_rank(stage: &str) -> usize {
    const PIPELINE: [&str; 4] = [
        CAPTURE_TO_MASK,
        CAPTURE_TO_SKELETON,
        MASK_TO_SPLINE,
        SPLINE_TO_COMMAND,
    ];
    if let Some(i) = PIPELINE.iter().position(|s| *s == stage) {
        return i;
    }
    if stage == CYCLE {
        return PIPELINE.len();
    }
    CyclePhase::ALL
        .iter()
        .position(|p| phase_stage(*p) == stage)
        .map_or(usize::MAX, |i| PIPELINE.len() + 1 + i)
}

fn ms(ns: u64) -> f64 {
    ns as f64 / 1e6
}

impl Profile {
    /// The profile of every message read from `recording` (a damaged recording contributes
    /// what was read before the damage).
    pub fn from_recording(recording: &Recording) -> Result<Profile, ProfileError> {
        let mut c = Collector::default();

        // Decode what the stages need; count what does not decode.
        let mut undecodable: Vec<String> = Vec::new();
        let mut masks: Vec<MaskHeader> = Vec::new();
        for m in recording.messages_on(MASKS.name) {
            match m.decode_slice::<MaskHeader>() {
                Ok((h, _)) => masks.push(h),
                Err(e) => undecodable.push(e.to_string()),
            }
        }
        let mut splines: Vec<SplineState> = Vec::new();
        for m in recording.messages_on(SPLINE_STATES.name) {
            match m.decode::<SplineState>() {
                Ok(s) => splines.push(s),
                Err(e) => undecodable.push(e.to_string()),
            }
        }
        let mut commands: Vec<MotionCommand> = Vec::new();
        for m in recording.messages_on(MOTION_COMMANDS.name) {
            match m.decode::<MotionCommand>() {
                Ok(s) => commands.push(s),
                Err(e) => undecodable.push(e.to_string()),
            }
        }
        let mut events: Vec<CycleEvent> = Vec::new();
        for m in recording.messages_on(CYCLE_EVENTS.name) {
            match m.decode::<CycleEvent>() {
                Ok(s) => events.push(s),
                Err(e) => undecodable.push(e.to_string()),
            }
        }
        if let Some(first) = undecodable.first() {
            c.notes.push(format!(
                "{} messages do not decode and were skipped, the first: {first}",
                undecodable.len()
            ));
        }

        // capture→mask / capture→skeleton, and the mask stamps of each frame.
        let mut mask_stamps: HashMap<u64, Vec<u64>> = HashMap::new();
        let (mut bad_kind, mut negative_masks) = (0usize, 0usize);
        for m in &masks {
            let stage = match m.kind() {
                Ok(MaskKind::Mask) => CAPTURE_TO_MASK,
                Ok(MaskKind::Skeleton) => CAPTURE_TO_SKELETON,
                Err(_) => {
                    bad_kind += 1;
                    continue;
                }
            };
            mask_stamps.entry(m.frame_id).or_default().push(m.stamp_ns);
            match m.stamp_ns.checked_sub(m.source_stamp_ns) {
                Some(latency) => c.push(stage, latency),
                None => negative_masks += 1,
            }
        }
        c.note(bad_kind, || {
            format!("{bad_kind} masks have an invalid kind and were skipped")
        });
        c.note(negative_masks, || {
            format!("{negative_masks} masks are stamped before their camera frame (skipped)")
        });

        // mask→spline, and the spline stamps of each last frame id.
        let mut spline_stamps: HashMap<u64, Vec<u64>> = HashMap::new();
        let (mut no_frames, mut no_mask) = (0usize, Vec::new());
        for s in &splines {
            if s.frame_ids().is_empty() {
                no_frames += 1;
                continue;
            }
            let frame = s.answers_frame;
            spline_stamps.entry(frame).or_default().push(s.stamp_ns);
            let reference = mask_stamps
                .get(&frame)
                .and_then(|stamps| latest_at_or_before(stamps, s.stamp_ns));
            match reference {
                Some(mask_ns) => c.push(MASK_TO_SPLINE, s.stamp_ns - mask_ns),
                None => no_mask.push(frame),
            }
        }
        c.note(no_frames, || {
            format!("{no_frames} spline states name no frame and were skipped")
        });
        c.note(no_mask.len(), || {
            format!(
                "{} spline states have no mask of their last frame stamped before them (frames {})",
                no_mask.len(),
                list(&no_mask)
            )
        });

        // spline→command.
        let mut no_spline = Vec::new();
        for m in commands.iter().filter(|m| m.frame_id != 0) {
            let reference = spline_stamps
                .get(&m.frame_id)
                .and_then(|stamps| latest_at_or_before(stamps, m.stamp_ns));
            match reference {
                Some(spline_ns) => c.push(SPLINE_TO_COMMAND, m.stamp_ns - spline_ns),
                None => no_spline.push(m.frame_id),
            }
        }
        c.note(no_spline.len(), || {
            format!(
                "{} motion commands have no spline state of their frame stamped before them (frames {})",
                no_spline.len(),
                list(&no_spline)
            )
        });

        // Cycles and phases.
        let (mut bad_phase, mut reversed) = (0usize, 0usize);
        for e in &events {
            let Ok(phase) = e.phase() else {
                bad_phase += 1;
                continue;
            };
            match e.end_ns.checked_sub(e.start_ns) {
                Some(d) => c.push(phase_stage(phase), d),
                None => reversed += 1,
            }
        }
        c.note(bad_phase, || {
            format!("{bad_phase} cycle events have an invalid phase and were skipped")
        });
        c.note(reversed, || {
            format!("{reversed} cycle events end before they start (skipped)")
        });

        for (stage, what) in [
            (CAPTURE_TO_MASK, "masks"),
            (MASK_TO_SPLINE, "spline states matched to masks"),
            (
                SPLINE_TO_COMMAND,
                "motion commands matched to spline states",
            ),
            (CYCLE, "cycle events of phase cycle"),
        ] {
            if !c.stages.iter().any(|(s, _)| *s == stage) {
                c.notes
                    .push(format!("no {stage} samples: the recording has no {what}"));
            }
        }

        c.stages.sort_by_key(|(stage, _)| stage_rank(stage));
        let mut rows = Vec::with_capacity(c.stages.len());
        let mut samples = Vec::with_capacity(c.stages.len());
        let mut clamped = 0usize;
        for (stage, values) in &c.stages {
            let mut h =
                Histogram::<u64>::new_with_bounds(LOWEST_NS, HIGHEST_NS, SIGNIFICANT_DIGITS)
                    .map_err(|e| ProfileError::Histogram(e.to_string()))?;
            for v in values {
                clamped += usize::from(*v > HIGHEST_NS);
                h.saturating_record(*v);
            }
            rows.push(ProfileRow {
                stage: (*stage).to_string(),
                count: h.len(),
                p50_ns: h.value_at_quantile(0.5),
                p90_ns: h.value_at_quantile(0.9),
                p99_ns: h.value_at_quantile(0.99),
                max_ns: h.max(),
            });
            samples.push(StageSamples {
                stage: (*stage).to_string(),
                values_ms: values.iter().map(|v| ms(*v)).collect(),
            });
        }
        c.note(clamped, || {
            format!("{clamped} samples above 60 s were counted as 60 s")
        });
        Ok(Profile {
            rows,
            samples,
            notes: c.notes,
        })
    }

    /// The row of `stage`, if it has samples.
    pub fn row(&self, stage: &str) -> Option<&ProfileRow> {
        self.rows.iter().find(|r| r.stage == stage)
    }

    /// The samples of `stage` in milliseconds, if it has any.
    pub fn samples_ms(&self, stage: &str) -> Option<&[f64]> {
        self.samples
            .iter()
            .find(|s| s.stage == stage)
            .map(|s| s.values_ms.as_slice())
    }

    /// The rows as CSV: header `stage,count,p50_ms,p90_ms,p99_ms,max_ms`, milliseconds with
    /// three decimals (microseconds).
    pub fn csv(&self) -> String {
        let mut out = String::from("stage,count,p50_ms,p90_ms,p99_ms,max_ms\n");
        for r in &self.rows {
            let _ = writeln!(
                out,
                "{},{},{:.3},{:.3},{:.3},{:.3}",
                r.stage,
                r.count,
                ms(r.p50_ns),
                ms(r.p90_ns),
                ms(r.p99_ns),
                ms(r.max_ns)
            );
        }
        out
    }

    /// Writes [`csv`](Self::csv) to `path`.
    pub fn write_csv(&self, path: &Path) -> Result<(), ProfileError> {
        std::fs::write(path, self.csv()).map_err(|error| ProfileError::Io {
            path: path.to_path_buf(),
            error,
        })
    }

    /// The rows as a Markdown table, milliseconds with three decimals.
    pub fn markdown_table(&self) -> String {
        let mut out = String::from(
            "| stage | count | p50 [ms] | p90 [ms] | p99 [ms] | max [ms] |\n\
             |---|---:|---:|---:|---:|---:|\n",
        );
        for r in &self.rows {
            let _ = writeln!(
                out,
                "| {} | {} | {:.3} | {:.3} | {:.3} | {:.3} |",
                r.stage,
                r.count,
                ms(r.p50_ns),
                ms(r.p90_ns),
                ms(r.p99_ns),
                ms(r.max_ns)
            );
        }
        out
    }
}

/// `1, 2, 3` (the first ten, then `…`).
fn list(ids: &[u64]) -> String {
    let mut text = ids
        .iter()
        .take(10)
        .map(u64::to_string)
        .collect::<Vec<_>>()
        .join(", ");
    if ids.len() > 10 {
        text.push_str(", …");
    }
    text
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::RecordingWriter;
    use shm_schema::services::ServiceSpec;
    use shm_schema::{CycleOutcome, Payload, Pose7};

    const MS: u64 = 1_000_000;

    fn mask_message(kind: MaskKind, frame: u64, stamp: u64, source: u64) -> Vec<u8> {
        let header = MaskHeader::new(kind, frame, stamp, source, 2, 2);
        let mut bytes = header.as_bytes().to_vec();
        bytes.extend_from_slice(&[0, 255, 255, 0]);
        bytes
    }

    fn spline(frames: &[u64], stamp: u64) -> Vec<u8> {
        let mut s = SplineState::EMPTY;
        s.set_frame_ids(frames).unwrap();
        s.answers_frame = frames.last().copied().unwrap_or_default();
        s.stamp_ns = stamp;
        s.as_bytes().to_vec()
    }

    fn command(frame: u64, stamp: u64) -> Vec<u8> {
        let mut c = MotionCommand::new(1, stamp, shm_schema::MotionKind::Move, Pose7::IDENTITY, 0);
        c.frame_id = frame;
        c.as_bytes().to_vec()
    }

    fn event(phase: CyclePhase, start: u64, end: u64) -> Vec<u8> {
        CycleEvent::new(1, 0, phase, start, end, CycleOutcome::Ok)
            .as_bytes()
            .to_vec()
    }

    /// Writes the messages (log time = publish time = 0, the profile reads only the payloads'
    /// own stamps) and reads them back.
    fn recording(messages: &[(ServiceSpec, Vec<u8>)]) -> (tempfile::TempDir, Recording) {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("profile.mcap");
        let mut writer = RecordingWriter::create(&path).unwrap();
        for (spec, data) in messages {
            writer.write(spec, 0, 0, data).unwrap();
        }
        writer.finish().unwrap();
        let recording = Recording::open(&path).unwrap();
        assert!(recording.damage.is_none());
        (dir, recording)
    }

    /// HDR percentiles are the upper ends of their buckets: at or above the sample, within 0.1 %.
    fn assert_hdr(got_ns: u64, sample_ns: u64) {
        assert!(
            got_ns >= sample_ns && got_ns - sample_ns <= sample_ns / 1000,
            "{got_ns} is not {sample_ns} to 3 significant digits"
        );
    }

    /// A CSV line or table row: stage, count, and four millisecond values that match
    /// `expected_ms` to the histograms' 3 significant digits (and print with 3 decimals).
    fn assert_fields(line: &str, sep: char, stage: &str, count: u64, expected_ms: [f64; 4]) {
        let fields: Vec<&str> = line.split(sep).map(str::trim).collect();
        assert_eq!(fields.len(), 6, "{line}");
        assert_eq!(
            (fields[0], fields[1]),
            (stage, count.to_string().as_str()),
            "{line}"
        );
        for (field, expected) in fields[2..].iter().zip(expected_ms) {
            assert_eq!(field.split('.').nth(1).map(str::len), Some(3), "{line}");
            let v: f64 = field.parse().unwrap();
            assert!(
                v >= expected && v - expected <= expected / 1000.0 + 5e-4,
                "{line}"
            );
        }
    }

    fn known_answer_messages() -> Vec<(ServiceSpec, Vec<u8>)> {
        let mut m = Vec::new();
        for f in 1..=4u64 {
            let capture = f * 1_000 * MS;
            // Mask after f ms, skeleton 0.5 ms later.
            m.push((
                MASKS,
                mask_message(MaskKind::Mask, f, capture + f * MS, capture),
            ));
            let skeleton = capture + f * MS + MS / 2;
            m.push((
                MASKS,
                mask_message(MaskKind::Skeleton, f, skeleton, capture),
            ));
            // The spline 10·f ms after the skeleton, fitted to frames 1..=f.
            let frames: Vec<u64> = (1..=f).collect();
            let spline_ns = skeleton + 10 * f * MS;
            m.push((SPLINE_STATES, spline(&frames, spline_ns)));
            // The command 2 ms (frame 4: 7 ms) after its spline.
            let after = if f == 4 { 7 * MS } else { 2 * MS };
            m.push((MOTION_COMMANDS, command(f, spline_ns + after)));
        }
        // Skipped: a command not from a frame, and one whose frame has no spline.
        m.push((MOTION_COMMANDS, command(0, 5)));
        m.push((MOTION_COMMANDS, command(99, 10_000 * MS)));
        // A spline stamped before the only mask of its frame: no sample, a note.
        m.push((MASKS, mask_message(MaskKind::Mask, 50, 900 * MS, 800 * MS)));
        m.push((SPLINE_STATES, spline(&[50], 850 * MS)));
        // Cycles of 100, 200, 300 ms, phases, and a reversed event.
        for (i, d) in [100u64, 300, 200].iter().enumerate() {
            let start = (i as u64 + 1) * 10_000 * MS;
            m.push((
                CYCLE_EVENTS,
                event(CyclePhase::Cycle, start, start + d * MS),
            ));
        }
        m.push((CYCLE_EVENTS, event(CyclePhase::Plan, 0, 3 * MS)));
        m.push((CYCLE_EVENTS, event(CyclePhase::Perceive, 0, 40 * MS)));
        m.push((CYCLE_EVENTS, event(CyclePhase::Perceive, 0, 60 * MS)));
        m.push((CYCLE_EVENTS, event(CyclePhase::Move, 10, 5)));
        m
    }

    #[test]
    fn known_stamps_give_known_latencies() {
        let (_dir, rec) = recording(&known_answer_messages());
        let p = Profile::from_recording(&rec).unwrap();
        let stages: Vec<&str> = p.rows.iter().map(|r| r.stage.as_str()).collect();
        assert_eq!(
            stages,
            [
                CAPTURE_TO_MASK,
                CAPTURE_TO_SKELETON,
                MASK_TO_SPLINE,
                SPLINE_TO_COMMAND,
                CYCLE,
                "perceive",
                "plan"
            ]
        );

        // capture→mask: 1, 2, 3, 4 ms and the extra frame's 100 ms.
        let r = p.row(CAPTURE_TO_MASK).unwrap();
        assert_eq!(r.count, 5);
        assert_hdr(r.p50_ns, 3 * MS); // the 3rd of 5
        assert_hdr(r.p90_ns, 100 * MS);
        assert_hdr(r.max_ns, 100 * MS);
        assert_eq!(
            p.samples_ms(CAPTURE_TO_MASK).unwrap(),
            &[1.0, 2.0, 3.0, 4.0, 100.0]
        );
        assert_eq!(
            p.samples_ms(CAPTURE_TO_SKELETON).unwrap(),
            &[1.5, 2.5, 3.5, 4.5]
        );

        // mask→spline: from the skeleton (the latest mask of the frame before the spline).
        assert_eq!(
            p.samples_ms(MASK_TO_SPLINE).unwrap(),
            &[10.0, 20.0, 30.0, 40.0]
        );
        let r = p.row(MASK_TO_SPLINE).unwrap();
        assert_hdr(r.p50_ns, 20 * MS); // ceil(0.5 · 4) = 2nd
        assert_hdr(r.p90_ns, 40 * MS);
        assert_hdr(r.p99_ns, 40 * MS);

        // spline→command: 2, 2, 2, 7 ms; frame ids 0 and 99 skipped.
        let r = p.row(SPLINE_TO_COMMAND).unwrap();
        assert_eq!(r.count, 4);
        assert_hdr(r.p50_ns, 2 * MS);
        assert_hdr(r.p99_ns, 7 * MS);
        assert_hdr(r.max_ns, 7 * MS);

        let r = p.row(CYCLE).unwrap();
        assert_eq!(r.count, 3);
        assert_hdr(r.p50_ns, 200 * MS);
        assert_hdr(r.max_ns, 300 * MS);
        assert_eq!(p.samples_ms(CYCLE).unwrap(), &[100.0, 300.0, 200.0]);
        assert_eq!(p.row("perceive").unwrap().count, 2);
        assert_hdr(p.row("plan").unwrap().p50_ns, 3 * MS);
        assert!(p.row("move").is_none(), "its only event is reversed");

        let notes = p.notes.join("\n");
        assert!(
            notes.contains(
                "1 spline states have no mask of their last frame stamped before them (frames 50)"
            ),
            "{notes}"
        );
        assert!(notes.contains("1 motion commands have no spline state of their frame stamped before them (frames 99)"), "{notes}");
        assert!(
            notes.contains("1 cycle events end before they start"),
            "{notes}"
        );
        assert_eq!(p.notes.len(), 3, "{notes}");
    }

    #[test]
    fn csv_and_markdown_hold_the_rows() {
        let (_dir, rec) = recording(&known_answer_messages());
        let p = Profile::from_recording(&rec).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("latency.csv");
        p.write_csv(&path).unwrap();
        let csv = std::fs::read_to_string(&path).unwrap();
        let lines: Vec<&str> = csv.lines().collect();
        assert_eq!(lines[0], "stage,count,p50_ms,p90_ms,p99_ms,max_ms");
        assert_eq!(lines.len(), 1 + p.rows.len());
        assert_fields(lines[3], ',', "mask→spline", 4, [20.0, 40.0, 40.0, 40.0]);
        assert_fields(lines[5], ',', "cycle", 3, [200.0, 300.0, 300.0, 300.0]);

        let table = p.markdown_table();
        let rows: Vec<&str> = table.lines().collect();
        assert_eq!(
            rows[0],
            "| stage | count | p50 [ms] | p90 [ms] | p99 [ms] | max [ms] |"
        );
        assert_eq!(rows[1], "|---|---:|---:|---:|---:|---:|");
        assert_fields(
            rows[5].trim_matches(|c| c == '|' || c == ' '),
            '|',
            "spline→command",
            4,
            [2.0, 7.0, 7.0, 7.0],
        );

        let err = p
            .write_csv(&dir.path().join("no/dir/latency.csv"))
            .unwrap_err();
        assert!(
            err.to_string().contains("no/dir/latency.csv: cannot write"),
            "{err}"
        );
    }

    #[test]
    fn an_empty_recording_has_no_rows_and_says_why() {
        let (_dir, rec) = recording(&[]);
        let p = Profile::from_recording(&rec).unwrap();
        assert!(p.rows.is_empty() && p.samples.is_empty());
        assert_eq!(p.notes.len(), 4, "{:?}", p.notes);
        assert!(
            p.notes[0].starts_with("no capture→mask samples"),
            "{:?}",
            p.notes
        );
        assert_eq!(p.csv(), "stage,count,p50_ms,p90_ms,p99_ms,max_ms\n");
    }

    #[test]
    fn undecodable_and_clamped_samples_are_noted() {
        let (_dir, mut rec) =
            recording(&[(CYCLE_EVENTS, event(CyclePhase::Cycle, 0, 90_000 * MS))]);
        // A cycle event cut short, as a recording from another build would hold.
        let mut broken = rec.messages[0].clone();
        broken.data.truncate(10);
        rec.messages.push(broken);
        let p = Profile::from_recording(&rec).unwrap();
        let r = p.row(CYCLE).unwrap();
        assert_eq!(r.count, 1);
        assert_hdr(r.max_ns, HIGHEST_NS);
        assert_eq!(
            p.samples_ms(CYCLE).unwrap(),
            &[90_000.0],
            "raw samples stay exact"
        );
        let notes = p.notes.join("\n");
        assert!(notes.contains("1 messages do not decode and were skipped, the first: topic `dlograsp/rt_loop/cycle_events`, message 0"), "{notes}");
        assert!(
            notes.contains("1 samples above 60 s were counted as 60 s"),
            "{notes}"
        );
    }
}
