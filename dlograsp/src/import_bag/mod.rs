//! `dlograsp import-bag RUN.bag --out CAPTURE`: a capture folder from a ROS 1 bag of the real
//! robot's hand camera and TF.
//!
//! The bag holds the camera streaming the whole time, its `camera_info`, and `/tf` and
//! `/tf_static`. The import keeps one image per look-and-move stop (the first taken once the
//! camera had settled, see [`rest`]), poses it by TF's `map → camera` at the image's stamp
//! (through chains, interpolated, within a maximum age, never extrapolated: the ros-adapter's
//! [`TfBuffer`]), and writes `camera.json` from the first `camera_info`, `rgb/NNN.png` and
//! `frames.json` without masks, depth or prompt: `dlograsp perceive` adds those, then
//! `reconstruct` runs on the folder.
//!
//! The bag is read twice, message by message, so that its size does not matter: first the TF,
//! the `camera_info` and every image's stamp, then the chosen images' pixels. The output is
//! written into a folder beside `--out` and renamed into place at the end: a failure leaves no
//! half capture.

pub mod bag;
pub mod layout;
pub mod rest;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use dlo_capture::{CaptureError, CaptureWriter, ImageRecord};
use dlo_core::camera::Camera;
use dlo_core::pose::{CameraOptical, Pose, World};
use dlo_graph::ros::RosSection;
use ros_adapter::convert;
use ros_adapter::msg::{sensor_msgs, tf2_msgs};
use ros_adapter::tf::TfBuffer;

use bag::{Bag, RawMessage};
use rest::{RestThresholds, Verdict};

/// ROS's TF topics.
pub const TF_TOPIC: &str = "/tf";
/// ROS's latched TF topic of the fixed transforms.
pub const TF_STATIC_TOPIC: &str = "/tf_static";

/// How many skipped images are named one by one before the rest are only counted.
const WARN_EACH: usize = 5;

/// Why an import failed. Every variant names the file, and the topic and message where one is
/// at fault.
#[derive(Debug, thiserror::Error)]
pub enum ImportError {
    /// A file could not be opened, read or written (no such file, permissions).
    #[error("{path}: {error}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What the OS said.
        error: std::io::Error,
    },
    /// The file is not a ROS 1 bag of format 2.0.
    #[error("{path}: not a ROS 1 bag: {reason}")]
    NotABag {
        /// The file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// The bag's recorder did not close it (killed, or still recording): it has no index.
    /// `rosbag reindex` rebuilds it.
    #[error("{path}: the bag has no index (its recorder was killed or is still writing it); rebuild it with `rosbag reindex {path}`")]
    Unindexed {
        /// The file.
        path: PathBuf,
    },
    /// The file ends before the records its header promises: an interrupted copy or a full
    /// disk. Copy it again (`rosbag reindex` recovers what a killed recorder wrote).
    #[error("{path}: truncated at byte {offset} of {len}: {what}; the file was cut (copy it again, or recover what is there with `rosbag reindex`)")]
    Truncated {
        /// The file.
        path: PathBuf,
        /// Where the first incomplete record starts (or the end of the file).
        offset: u64,
        /// The file's length.
        len: u64,
        /// What is missing.
        what: String,
    },
    /// A record cannot be read.
    #[error("{path}: damaged record at byte {offset}: {reason}")]
    Damaged {
        /// The file.
        path: PathBuf,
        /// Where the record starts (for a message: its chunk).
        offset: u64,
        /// What is wrong.
        reason: String,
    },
    /// A topic the import needs is not in the bag: give the right one with the option named.
    #[error("{path}: no {what} topic `{topic}` (give it with {option}); the bag has: {topics}")]
    TopicMissing {
        /// The bag.
        path: PathBuf,
        /// What the topic is for.
        what: &'static str,
        /// The topic looked for.
        topic: String,
        /// The option that names it.
        option: &'static str,
        /// The bag's topics and their types.
        topics: String,
    },
    /// A topic carries another message type (or another definition of it) than the import
    /// decodes.
    #[error("{path}: topic `{topic}` carries {found}, expected {expected}")]
    WrongType {
        /// The bag.
        path: PathBuf,
        /// The topic.
        topic: String,
        /// The connection's type and MD5 sum.
        found: String,
        /// The type decoded into and its MD5 sum.
        expected: String,
    },
    /// A message does not decode as its type.
    #[error("{path}: `{topic}` message {index}: cannot decode: {reason}")]
    Decode {
        /// The bag.
        path: PathBuf,
        /// The topic.
        topic: String,
        /// The message's number on its topic, from 0.
        index: usize,
        /// What failed.
        reason: String,
    },
    /// An image's encoding is not one the import converts (`rgb8`, `bgr8`).
    #[error(
        "{path}: `{topic}` message {index}: encoding `{encoding}` (the import takes rgb8 or bgr8)"
    )]
    Encoding {
        /// The bag.
        path: PathBuf,
        /// The topic.
        topic: String,
        /// The message's number on its topic, from 0.
        index: usize,
        /// The encoding found.
        encoding: String,
    },
    /// A message has a field the import cannot use (an image's size or rows, camera_info's
    /// `K` or `D`, a change of image size).
    #[error("{path}: `{topic}` message {index}: {reason}")]
    BadMessage {
        /// The bag.
        path: PathBuf,
        /// The topic.
        topic: String,
        /// The message's number on its topic, from 0.
        index: usize,
        /// What is wrong, naming the field.
        reason: String,
    },
    /// A topic the import needs has no message.
    #[error("{path}: topic `{topic}` has no message")]
    Empty {
        /// The bag.
        path: PathBuf,
        /// The topic.
        topic: String,
    },
    /// Fewer than two stops were found (a capture needs frames 0 and 1): the camera never
    /// stayed still long enough by the thresholds, or TF lacks the camera frame.
    #[error(
        "{path}: {found} rest stop(s) among {images} images, a capture needs at least 2: {detail}"
    )]
    TooFewStops {
        /// The bag.
        path: PathBuf,
        /// Stops found.
        found: usize,
        /// Images read.
        images: usize,
        /// The counts and the calmest window seen, to choose thresholds by.
        detail: String,
    },
    /// An option is invalid.
    #[error("{option}: {reason}")]
    Option {
        /// The option.
        option: &'static str,
        /// Why.
        reason: String,
    },
    /// `--out` exists and is not empty: nothing is replaced without `--overwrite`.
    #[error("{path}: exists and is not empty; pass --overwrite to replace it")]
    OutExists {
        /// The folder.
        path: PathBuf,
    },
    /// Writing the capture failed.
    #[error(transparent)]
    Write(#[from] CaptureError),
}

impl ImportError {
    pub(crate) fn io(path: &Path, error: std::io::Error) -> Self {
        ImportError::Io {
            path: path.to_path_buf(),
            error,
        }
    }
}

/// What to take from the bag and how.
#[derive(Debug, Clone, PartialEq)]
pub struct ImportOptions {
    /// The camera's `sensor_msgs/Image` topic.
    pub image_topic: String,
    /// Its `sensor_msgs/CameraInfo` topic.
    pub camera_info_topic: String,
    /// The world frame of the poses.
    pub map_frame: String,
    /// The camera's optical frame.
    pub camera_frame: String,
    /// When the camera is at rest.
    pub rest: RestThresholds,
    /// The farthest a TF sample used may be from the stamp looked up (ns).
    pub max_tf_age_ns: i64,
    /// Replace a non-empty `--out`.
    pub overwrite: bool,
}

impl Default for ImportOptions {
    /// The HSR's names and TF age as the ros-adapter uses them (`[ros]`'s defaults), the rest
    /// thresholds' defaults, no overwrite.
    fn default() -> Self {
        let ros = RosSection::default();
        ImportOptions {
            image_topic: ros.image_topic,
            camera_info_topic: ros.camera_info_topic,
            map_frame: ros.map_frame,
            camera_frame: ros.camera_frame,
            rest: RestThresholds::default(),
            max_tf_age_ns: ros.max_tf_age_ms as i64 * 1_000_000,
            overwrite: false,
        }
    }
}

impl ImportOptions {
    fn check(&self) -> Result<(), ImportError> {
        for (option, topic) in [
            ("--image-topic", &self.image_topic),
            ("--camera-info-topic", &self.camera_info_topic),
        ] {
            if !topic.starts_with('/') || topic.len() < 2 {
                return Err(ImportError::Option {
                    option,
                    reason: format!("`{topic}` must be an absolute topic name"),
                });
            }
        }
        for (option, frame) in [
            ("--map-frame", &self.map_frame),
            ("--camera-frame", &self.camera_frame),
        ] {
            if frame.trim_start_matches('/').is_empty() {
                return Err(ImportError::Option {
                    option,
                    reason: "must name a frame".into(),
                });
            }
        }
        if self.max_tf_age_ns <= 0 {
            return Err(ImportError::Option {
                option: "--max-tf-age-ms",
                reason: "must be > 0".into(),
            });
        }
        if let Some(reason) = self.rest.invalid() {
            return Err(ImportError::Option {
                option: "--max-speed-mm-s/--max-rate-deg-s/--rest-window-s",
                reason,
            });
        }
        Ok(())
    }
}

/// What an import did.
#[derive(Debug, Clone, PartialEq)]
pub struct ImportSummary {
    /// The bag.
    pub bag: PathBuf,
    /// The capture folder written.
    pub out: PathBuf,
    /// The image topic.
    pub image_topic: String,
    /// Images read.
    pub images: usize,
    /// Rest stops found, one frame written for each.
    pub frames: usize,
    /// Images taken while the camera moved.
    pub moving: usize,
    /// Settled images after the first of their stop.
    pub same_stop: usize,
    /// Images without a pose at their stamp.
    pub no_pose: usize,
    /// Images with a pose, but without TF across the rest window before them.
    pub window_unknown: usize,
    /// TF transforms refused (invalid numbers or frame ids).
    pub tf_refused: usize,
    /// What the user should know: skipped images and why, refused transforms.
    pub warnings: Vec<String>,
}

impl ImportSummary {
    /// `read 180 images of /hsrb/hand_camera/image_raw from run.bag: 6 rest stops, wrote 6
    /// frames to out/cap; skipped 150 in motion, 20 later in a stop, 0 without TF at the
    /// stamp, 4 without TF across the rest window`.
    pub fn one_line(&self) -> String {
        format!(
            "read {} images of {} from {}: {} rest stops, wrote {} frames to {}; skipped {} in motion, {} later in a stop, {} without TF at the stamp, {} without TF across the rest window",
            self.images,
            self.image_topic,
            self.bag.display(),
            self.frames,
            self.frames,
            self.out.display(),
            self.moving,
            self.same_stop,
            self.no_pose,
            self.window_unknown,
        )
    }
}

/// One image's place in the bag.
#[derive(Debug, Clone, Copy)]
struct ImageStamp {
    stamp_ns: i64,
    index: usize,
    width: u32,
    height: u32,
}

/// What the first pass collects.
struct FirstPass {
    tf: TfBuffer,
    tf_refused: Vec<String>,
    camera: Option<(usize, shm_schema::CameraIntrinsics)>,
    images: Vec<ImageStamp>,
}

fn seconds(stamp_ns: i64) -> String {
    format!(
        "{}.{:09}",
        stamp_ns.div_euclid(1_000_000_000),
        stamp_ns.rem_euclid(1_000_000_000)
    )
}

fn first_pass(bag: &Bag, o: &ImportOptions) -> Result<FirstPass, ImportError> {
    let mut pass = FirstPass {
        tf: TfBuffer::new(i64::MAX),
        tf_refused: Vec::new(),
        camera: None,
        images: Vec::new(),
    };
    let path = bag.path().to_path_buf();
    let bad = |raw: &RawMessage<'_>, reason: String| ImportError::BadMessage {
        path: path.clone(),
        topic: raw.connection.topic.clone(),
        index: raw.index,
        reason,
    };
    bag.for_each(|raw| {
        let topic = raw.connection.topic.as_str();
        if topic == TF_TOPIC || topic == TF_STATIC_TOPIC {
            let msg: tf2_msgs::TFMessage = bag.decode(&raw)?;
            for t in &msg.transforms {
                let (tr, q) = (&t.transform.translation, &t.transform.rotation);
                let inserted = pass.tf.insert_raw(
                    &t.header.frame_id,
                    &t.child_frame_id,
                    convert::stamp_ns(&t.header.stamp),
                    [tr.x, tr.y, tr.z],
                    [q.x, q.y, q.z, q.w],
                    topic == TF_STATIC_TOPIC,
                );
                if let Err(e) = inserted {
                    pass.tf_refused
                        .push(format!("`{topic}` message {}: {e}", raw.index));
                }
            }
        } else if topic == o.camera_info_topic {
            let info: sensor_msgs::CameraInfo = bag.decode(&raw)?;
            match &pass.camera {
                None => {
                    let camera = convert::intrinsics(&info, topic)
                        .map_err(|e| bad(&raw, format!("`{}` {}", e.field, e.reason)))?;
                    pass.camera = Some((raw.index, camera));
                }
                Some((first, c)) if (info.width, info.height) != (c.width, c.height) => {
                    return Err(bad(
                        &raw,
                        format!(
                            "`width`, `height` changed to {} x {} from {} x {} (message {first}); a capture has one camera size",
                            info.width, info.height, c.width, c.height
                        ),
                    ));
                }
                Some(_) => {}
            }
        } else if topic == o.image_topic {
            let image: sensor_msgs::Image = bag.decode(&raw)?;
            if !matches!(image.encoding.as_str(), "rgb8" | "bgr8") {
                return Err(ImportError::Encoding {
                    path: path.clone(),
                    topic: topic.to_string(),
                    index: raw.index,
                    encoding: image.encoding,
                });
            }
            pass.images.push(ImageStamp {
                stamp_ns: convert::stamp_ns(&image.header.stamp),
                index: raw.index,
                width: image.width,
                height: image.height,
            });
        }
        Ok(())
    })?;
    Ok(pass)
}

/// The packed RGB8 pixels of the images numbered in `wanted`, from the second pass.
fn read_images(
    bag: &Bag,
    topic: &str,
    wanted: &[usize],
) -> Result<BTreeMap<usize, Vec<u8>>, ImportError> {
    let mut out = BTreeMap::new();
    bag.for_each(|raw| {
        if raw.connection.topic != topic || wanted.binary_search(&raw.index).is_err() {
            return Ok(());
        }
        let image: sensor_msgs::Image = bag.decode(&raw)?;
        let view = convert::rgb8_view(&image, topic).map_err(|e| ImportError::BadMessage {
            path: bag.path().to_path_buf(),
            topic: topic.to_string(),
            index: raw.index,
            reason: format!("`{}` {}", e.field, e.reason),
        })?;
        out.insert(raw.index, view.bytes().collect());
        Ok(())
    })?;
    Ok(out)
}

/// Whether `dir` exists and holds anything.
fn non_empty(dir: &Path) -> Result<bool, ImportError> {
    match std::fs::read_dir(dir) {
        Ok(mut entries) => Ok(entries.next().is_some()),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(false),
        Err(e) => Err(ImportError::io(dir, e)),
    }
}

/// A folder beside `out` named after it, for `what` (`import`, `old`).
fn beside(out: &Path, what: &str) -> PathBuf {
    let name = out
        .file_name()
        .map_or_else(|| "capture".into(), |n| n.to_string_lossy().into_owned());
    let parent = out
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    parent.join(format!(".{name}.{what}-{}", std::process::id()))
}

/// Writes the capture into a folder beside `out`, then renames it into place (an existing
/// `out` is moved aside first and removed after).
fn write_capture(
    out: &Path,
    camera: &Camera,
    frames: &[ImageRecord<'_>],
) -> Result<(), ImportError> {
    let tmp = beside(out, "import");
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp).map_err(|e| ImportError::io(&tmp, e))?;
    }
    std::fs::create_dir_all(&tmp).map_err(|e| ImportError::io(&tmp, e))?;
    let written = CaptureWriter::new(&tmp).write_images(camera, frames, None);
    if let Err(e) = written {
        let _ = std::fs::remove_dir_all(&tmp);
        return Err(e.into());
    }
    let old = beside(out, "old");
    let had_out = out.exists();
    if had_out {
        std::fs::rename(out, &old).map_err(|e| ImportError::io(out, e))?;
    }
    if let Err(e) = std::fs::rename(&tmp, out) {
        if had_out {
            let _ = std::fs::rename(&old, out);
        }
        let _ = std::fs::remove_dir_all(&tmp);
        return Err(ImportError::io(out, e));
    }
    if had_out {
        std::fs::remove_dir_all(&old).map_err(|e| ImportError::io(&old, e))?;
    }
    Ok(())
}

/// Counts and the calmest window seen, for an error about too few stops.
fn stop_detail(verdicts: &[Verdict<ros_adapter::tf::TfError>], o: &ImportOptions) -> String {
    let (mut moving, mut no_pose, mut window) = (0, 0, 0);
    for v in verdicts {
        match v {
            Verdict::Moving(_) => moving += 1,
            Verdict::NoPose(_) => no_pose += 1,
            Verdict::WindowUnknown(_) => window += 1,
            Verdict::View(_) | Verdict::SameStop => {}
        }
    }
    let calmest = verdicts
        .iter()
        .filter_map(|v| match v {
            Verdict::Moving(e) => Some(e),
            _ => None,
        })
        .min_by(|a, b| a.translation_m.total_cmp(&b.translation_m));
    let w = o.rest.window_ns as f64 * 1e-9;
    let mut s = format!(
        "{moving} in motion, {no_pose} without TF at the stamp (`{}` → `{}`), {window} without TF across the rest window",
        o.map_frame, o.camera_frame,
    );
    if let Some(e) = calmest {
        s.push_str(&format!(
            "; the calmest window moved {:.2} mm/s and {:.3} °/s (thresholds {:.2} mm/s, {:.3} °/s over {w} s: --max-speed-mm-s, --max-rate-deg-s, --rest-window-s)",
            e.translation_m / w * 1e3,
            e.rotation_rad.to_degrees() / w,
            o.rest.max_speed_m_s * 1e3,
            o.rest.max_rate_rad_s.to_degrees(),
        ));
    }
    if let Some(Verdict::NoPose(e)) = verdicts.iter().find(|v| matches!(v, Verdict::NoPose(_))) {
        s.push_str(&format!("; first TF failure: {e}"));
    }
    s
}

/// Imports `bag_path` into the capture folder `out`.
pub fn run(bag_path: &Path, out: &Path, o: &ImportOptions) -> Result<ImportSummary, ImportError> {
    o.check()?;
    if out.exists() && !out.is_dir() {
        return Err(ImportError::Option {
            option: "--out",
            reason: format!("{} exists and is not a folder", out.display()),
        });
    }
    if !o.overwrite && non_empty(out)? {
        return Err(ImportError::OutExists {
            path: out.to_path_buf(),
        });
    }
    let bag = Bag::open(bag_path)?;
    let path = bag_path.to_path_buf();
    let missing = |what, topic: &str, option| ImportError::TopicMissing {
        path: path.clone(),
        what,
        topic: topic.to_string(),
        option,
        topics: bag.topic_list(),
    };
    for (what, topic, option) in [
        ("image", o.image_topic.as_str(), "--image-topic"),
        (
            "camera_info",
            o.camera_info_topic.as_str(),
            "--camera-info-topic",
        ),
        ("TF", TF_TOPIC, "a recording of /tf"),
    ] {
        if !bag.has_topic(topic) {
            return Err(missing(what, topic, option));
        }
    }
    bag.check_type::<sensor_msgs::Image>(&o.image_topic, &[])?;
    bag.check_type::<sensor_msgs::CameraInfo>(&o.camera_info_topic, &[])?;
    // Bags from before ROS Indigo record TF as `tf/tfMessage`: the same definition.
    for topic in [TF_TOPIC, TF_STATIC_TOPIC] {
        bag.check_type::<tf2_msgs::TFMessage>(topic, &["tf/tfMessage"])?;
    }

    let mut pass = first_pass(&bag, o)?;
    let Some((_, intrinsics)) = pass.camera else {
        return Err(ImportError::Empty {
            path,
            topic: o.camera_info_topic.clone(),
        });
    };
    if pass.images.is_empty() {
        return Err(ImportError::Empty {
            path,
            topic: o.image_topic.clone(),
        });
    }
    if let Some(i) = pass
        .images
        .iter()
        .find(|i| (i.width, i.height) != (intrinsics.width, intrinsics.height))
    {
        return Err(ImportError::BadMessage {
            path,
            topic: o.image_topic.clone(),
            index: i.index,
            reason: format!(
                "`width`, `height` are {} x {}, but `{}` says {} x {}",
                i.width, i.height, o.camera_info_topic, intrinsics.width, intrinsics.height
            ),
        });
    }
    let camera =
        dlo_ipc::convert::camera_from_wire(&intrinsics).map_err(|e| ImportError::BadMessage {
            path: path.clone(),
            topic: o.camera_info_topic.clone(),
            index: 0,
            reason: e.to_string(),
        })?;
    pass.images.sort_by_key(|i| (i.stamp_ns, i.index));

    let tf = &pass.tf;
    let world_from_camera = |t: i64| tf.lookup(&o.map_frame, &o.camera_frame, t, o.max_tf_age_ns);
    let stamps: Vec<i64> = pass.images.iter().map(|i| i.stamp_ns).collect();
    let verdicts = rest::select(&stamps, &o.rest, &world_from_camera);

    let mut summary = ImportSummary {
        bag: path.clone(),
        out: out.to_path_buf(),
        image_topic: o.image_topic.clone(),
        images: pass.images.len(),
        frames: 0,
        moving: 0,
        same_stop: 0,
        no_pose: 0,
        window_unknown: 0,
        tf_refused: pass.tf_refused.len(),
        warnings: Vec::new(),
    };
    let mut views: Vec<(usize, Pose<World, CameraOptical>)> = Vec::new();
    for (image, verdict) in pass.images.iter().zip(&verdicts) {
        match verdict {
            Verdict::View(pose) => views.push((
                image.index,
                Pose::<World, CameraOptical>::from_isometry(*pose).canonical(),
            )),
            Verdict::SameStop => summary.same_stop += 1,
            Verdict::Moving(_) => summary.moving += 1,
            Verdict::WindowUnknown(_) => summary.window_unknown += 1,
            Verdict::NoPose(e) => {
                summary.no_pose += 1;
                if summary.no_pose <= WARN_EACH {
                    summary.warnings.push(format!(
                        "{}: `{}` message {} (stamp {} s): no pose `{}` → `{}`: {e}; skipped",
                        path.display(),
                        o.image_topic,
                        image.index,
                        seconds(image.stamp_ns),
                        o.map_frame,
                        o.camera_frame
                    ));
                }
            }
        }
    }
    if summary.no_pose > WARN_EACH {
        summary.warnings.push(format!(
            "{}: {} more images without a pose at their stamp; skipped",
            path.display(),
            summary.no_pose - WARN_EACH
        ));
    }
    if let Some(first) = pass.tf_refused.first() {
        summary.warnings.push(format!(
            "{}: {} TF transforms refused, the first: {first}",
            path.display(),
            pass.tf_refused.len()
        ));
    }
    if views.len() < 2 {
        return Err(ImportError::TooFewStops {
            path,
            found: views.len(),
            images: pass.images.len(),
            detail: stop_detail(&verdicts, o),
        });
    }
    summary.frames = views.len();

    let mut wanted: Vec<usize> = views.iter().map(|(i, _)| *i).collect();
    wanted.sort_unstable();
    let pixels = read_images(&bag, &o.image_topic, &wanted)?;
    let records = views
        .iter()
        .map(|(index, pose)| {
            let rgb = pixels.get(index).ok_or_else(|| ImportError::Damaged {
                path: path.clone(),
                offset: 0,
                reason: format!(
                    "`{}` message {index} was not found again on the second reading",
                    o.image_topic
                ),
            })?;
            Ok(ImageRecord {
                rgb,
                world_from_camera: *pose,
            })
        })
        .collect::<Result<Vec<_>, ImportError>>()?;
    write_capture(out, &camera, &records)?;
    Ok(summary)
}
