//! Reading and writing capture folders.

use std::path::{Path, PathBuf};

use dlo_core::camera::{Camera, CameraError, Distortion};
use dlo_core::grid::{Grid, Mask};
use dlo_core::init::DepthKind;
use dlo_core::pipeline::{Frame, RelativeDepth};
use dlo_core::pose::{CameraOptical, Pose, PoseError, World};

use crate::fields::Obj;
use crate::json::{CameraJson, DepthJson, FrameJson, FramesJson, PoseJson};
use crate::{write_atomic, write_npy_f32, CaptureError};

/// The `frames.json` version this program reads and writes.
pub const FRAMES_VERSION: u64 = 1;

/// Where frame 0's relative depth is and what it holds.
#[derive(Debug, Clone, PartialEq)]
pub struct DepthSpec {
    /// The frame it belongs to.
    pub frame: usize,
    /// The `.npy` file.
    pub file: PathBuf,
    /// Depth or disparity.
    pub kind: DepthKind,
}

/// One frame entry of `frames.json`, validated.
#[derive(Debug, Clone, PartialEq)]
pub struct CaptureFrame {
    /// The RGB image, if given.
    pub image: Option<PathBuf>,
    /// The mask, if given.
    pub mask: Option<PathBuf>,
    /// The camera pose.
    pub world_from_camera: Pose<World, CameraOptical>,
}

/// A capture folder whose JSON files have been read and validated (images are read on demand).
#[derive(Debug, Clone)]
pub struct Capture {
    /// The folder.
    pub dir: PathBuf,
    /// The raw camera.
    pub camera: Camera,
    /// The frames in order.
    pub frames: Vec<CaptureFrame>,
    /// The relative depth, if given.
    pub depth: Option<DepthSpec>,
    /// The segmentation prompt, if given.
    pub prompt: Option<String>,
}

fn read_json(path: &Path) -> Result<serde_json::Value, CaptureError> {
    let text = std::fs::read_to_string(path).map_err(|e| CaptureError::io(path, e))?;
    serde_json::from_str(&text).map_err(|e| CaptureError::Json {
        path: path.to_path_buf(),
        message: e.to_string(),
    })
}

fn camera_from_json(path: &Path, c: &CameraJson) -> Result<Camera, CaptureError> {
    Camera::new(
        c.width,
        c.height,
        c.fx,
        c.fy,
        c.cx,
        c.cy,
        Distortion::from_array(c.distortion),
    )
    .map_err(|e| {
        let (field, reason) = match e {
            CameraError::NonFinite { field } => (field, "must be finite"),
            CameraError::NonPositive { field } => (field, "must be > 0"),
            CameraError::ZeroSize => ("width", "width and height must be > 0"),
        };
        CaptureError::field(path, field, reason)
    })
}

pub(crate) fn pose_from_json<A: dlo_core::pose::Frame, B: dlo_core::pose::Frame>(
    path: &Path,
    field: &str,
    p: &PoseJson,
) -> Result<Pose<A, B>, CaptureError> {
    Pose::from_translation_xyzw(p.translation, p.rotation_xyzw).map_err(|e| match e {
        PoseError::NonFinite { field: sub } => {
            CaptureError::field(path, format!("{field}.{sub}"), "must be finite numbers")
        }
        PoseError::NotUnitQuaternion { norm } => CaptureError::field(
            path,
            format!("{field}.rotation_xyzw"),
            format!("is not a unit quaternion (norm {norm})"),
        ),
    })
}

pub(crate) fn pose_to_json<A: dlo_core::pose::Frame, B: dlo_core::pose::Frame>(
    p: &Pose<A, B>,
) -> PoseJson {
    PoseJson {
        translation: p.translation_array(),
        rotation_xyzw: p.rotation_xyzw(),
    }
}

fn pose_at(o: &Obj<'_>, key: &str) -> Result<Pose<World, CameraOptical>, CaptureError> {
    let p = o.object(key)?;
    let json = PoseJson {
        translation: p.f64_array::<3>("translation")?,
        rotation_xyzw: p.f64_array::<4>("rotation_xyzw")?,
    };
    pose_from_json(o.file, &p.at, &json)
}

/// Reads and validates `camera.json` and `frames.json` of `dir`.
pub fn load_capture(dir: &Path) -> Result<Capture, CaptureError> {
    let camera_path = dir.join("camera.json");
    let value = read_json(&camera_path)?;
    let c = Obj::root(&camera_path, &value)?;
    let camera_json = CameraJson {
        width: c.usize("width")?,
        height: c.usize("height")?,
        fx: c.f64("fx")?,
        fy: c.f64("fy")?,
        cx: c.f64("cx")?,
        cy: c.f64("cy")?,
        distortion: c.f64_array::<5>("distortion")?,
    };
    let camera = camera_from_json(&camera_path, &camera_json)?;

    let frames_path = dir.join("frames.json");
    let value = read_json(&frames_path)?;
    let root = Obj::root(&frames_path, &value)?;
    match root.get("version").and_then(serde_json::Value::as_u64) {
        Some(FRAMES_VERSION) => {}
        Some(found) => {
            return Err(CaptureError::Version {
                path: frames_path,
                found,
                supported: FRAMES_VERSION,
            })
        }
        None => return Err(root.err("version", "missing or not a whole number")),
    }
    let entries = root.array("frames")?;
    if entries.len() < 2 {
        return Err(root.err(
            "frames",
            format!(
                "has {} frames; frames 0 and 1 are needed to initialise",
                entries.len()
            ),
        ));
    }
    let mut frames = Vec::with_capacity(entries.len());
    for f in &entries {
        let image = f.string("image")?;
        let mask = f.string("mask")?;
        if image.is_none() && mask.is_none() {
            return Err(CaptureError::field(
                &frames_path,
                f.at.clone(),
                "needs `mask` or `image`",
            ));
        }
        frames.push(CaptureFrame {
            image: image.map(|p| dir.join(p)),
            mask: mask.map(|p| dir.join(p)),
            world_from_camera: pose_at(f, "world_from_camera")?,
        });
    }
    let depth = match root.get("depth") {
        None => None,
        Some(_) => {
            let d = root.object("depth")?;
            let kind = match d.string("kind")? {
                Some("depth") => DepthKind::Depth,
                Some("disparity") => DepthKind::Disparity,
                other => {
                    return Err(d.err(
                        "kind",
                        format!("is {other:?}, expected \"depth\" or \"disparity\""),
                    ))
                }
            };
            let frame = d.usize("frame")?;
            if frame >= frames.len() {
                return Err(d.err(
                    "frame",
                    format!("is {frame}, but there are {} frames", frames.len()),
                ));
            }
            let file = d
                .string("file")?
                .ok_or_else(|| d.err("file", "is missing"))?;
            Some(DepthSpec {
                frame,
                file: dir.join(file),
                kind,
            })
        }
    };
    Ok(Capture {
        dir: dir.to_path_buf(),
        camera,
        frames,
        depth,
        prompt: root.string("prompt")?.map(str::to_owned),
    })
}

/// Reads an 8-bit mask PNG (any colour type, converted to luma; non-zero = DLO) of the camera's size.
/// A mask without any DLO pixel is read as it is.
pub fn read_mask(path: &Path, width: usize, height: usize) -> Result<Mask, CaptureError> {
    let img = image::open(path).map_err(|e| CaptureError::Image {
        path: path.to_path_buf(),
        reason: format!("cannot decode: {e}"),
    })?;
    // into: a grey mask (the usual PNG) is taken as it is, without a copy
    let luma = img.into_luma8();
    let (w, h) = (luma.width() as usize, luma.height() as usize);
    if (w, h) != (width, height) {
        return Err(CaptureError::Image {
            path: path.to_path_buf(),
            reason: format!("mask is {w}x{h}, but camera.json says {width}x{height}"),
        });
    }
    let mask = Grid::from_vec(w, h, luma.into_raw().into_iter().map(|p| p != 0).collect())
        .ok_or_else(|| CaptureError::Image {
            path: path.to_path_buf(),
            reason: "pixel buffer does not match the size".into(),
        })?;
    // An empty mask is a valid observation (the segmenter found nothing in this frame): the
    // estimator skips the view and says so, as it did live.
    Ok(mask)
}

impl Capture {
    /// Reads every frame's mask. A frame with an image but no mask needs the segmentation model.
    pub fn load_frames(&self) -> Result<Vec<Frame>, CaptureError> {
        let frames_path = self.dir.join("frames.json");
        self.frames
            .iter()
            .enumerate()
            .map(|(i, f)| {
                let Some(mask_path) = &f.mask else {
                    return Err(CaptureError::field(
                        &frames_path,
                        format!("frames[{i}].mask"),
                        "is missing: give a mask per frame, or segment the RGB images with \
                         `dlograsp perceive CAPTURE --models models.toml` (Grounded SAM 2)",
                    ));
                };
                Ok(Frame {
                    mask: read_mask(mask_path, self.camera.width(), self.camera.height())?,
                    world_from_camera: f.world_from_camera,
                })
            })
            .collect()
    }

    /// Reads frame 0's relative depth.
    pub fn load_depth(&self) -> Result<RelativeDepth, CaptureError> {
        let Some(spec) = &self.depth else {
            return Err(CaptureError::field(
                self.dir.join("frames.json"),
                "depth",
                "is missing: give depth.file, or estimate it from the RGB image with \
                 `dlograsp perceive CAPTURE --models models.toml` (Depth Anything V2)",
            ));
        };
        let values = crate::read_npy_f32(&spec.file, self.camera.width(), self.camera.height())?;
        Ok(RelativeDepth {
            frame: spec.frame,
            kind: spec.kind,
            values,
        })
    }
}

/// One frame to write into a capture folder.
#[derive(Debug, Clone, Copy)]
pub struct FrameRecord<'a> {
    /// The mask (raw image).
    pub mask: &'a Mask,
    /// Interleaved 8-bit RGB of the raw image, if any.
    pub rgb: Option<&'a [u8]>,
    /// The camera pose.
    pub world_from_camera: Pose<World, CameraOptical>,
}

/// One view of a capture of RGB images and poses only (no mask yet: `perceive` segments it).
#[derive(Debug, Clone, Copy)]
pub struct ImageRecord<'a> {
    /// Interleaved 8-bit RGB of the raw image, row-major, the camera's size.
    pub rgb: &'a [u8],
    /// The camera pose.
    pub world_from_camera: Pose<World, CameraOptical>,
}

/// Writes capture folders (docs/formats.md, version 1).
#[derive(Debug, Clone)]
pub struct CaptureWriter {
    dir: PathBuf,
}

fn encode_png(
    width: usize,
    height: usize,
    color: image::ExtendedColorType,
    data: &[u8],
    path: &Path,
) -> Result<(), CaptureError> {
    use image::ImageEncoder;
    let mut bytes = Vec::new();
    image::codecs::png::PngEncoder::new(&mut bytes)
        .write_image(data, width as u32, height as u32, color)
        .map_err(|e| CaptureError::Image {
            path: path.to_path_buf(),
            reason: format!("cannot encode: {e}"),
        })?;
    write_atomic(path, &bytes)
}

impl CaptureWriter {
    /// A writer into `dir` (`mask/`, and `rgb/`, `depth/` when there is something to put there).
    pub fn new(dir: &Path) -> Self {
        Self {
            dir: dir.to_path_buf(),
        }
    }

    /// `camera.json`.
    fn write_camera(&self, camera: &Camera) -> Result<(), CaptureError> {
        let d = camera.distortion();
        let cam = CameraJson {
            width: camera.width(),
            height: camera.height(),
            fx: camera.fx(),
            fy: camera.fy(),
            cx: camera.cx(),
            cy: camera.cy(),
            distortion: [d.k1, d.k2, d.p1, d.p2, d.k3],
        };
        write_atomic(&self.dir.join("camera.json"), &json_bytes(&cam))
    }

    /// Writes a folder of RGB images and poses only: `camera.json`, `rgb/NNN.png` and
    /// `frames.json` (last) with an `image` and no `mask` per frame, as a camera recording gives
    /// it; `dlograsp perceive` adds the masks and depth. Every image must have the camera's size.
    pub fn write_images(
        &self,
        camera: &Camera,
        frames: &[ImageRecord<'_>],
        prompt: Option<&str>,
    ) -> Result<(), CaptureError> {
        let rgb_dir = self.dir.join("rgb");
        std::fs::create_dir_all(&rgb_dir).map_err(|e| CaptureError::io(&rgb_dir, e))?;
        self.write_camera(camera)?;
        let (w, h) = (camera.width(), camera.height());
        let mut entries = Vec::with_capacity(frames.len());
        for (i, f) in frames.iter().enumerate() {
            let rel = format!("rgb/{i:03}.png");
            let path = self.dir.join(&rel);
            if f.rgb.len() != w * h * 3 {
                return Err(CaptureError::Image {
                    path,
                    reason: format!(
                        "{} bytes of RGB for a {w}x{h} camera (needs {})",
                        f.rgb.len(),
                        w * h * 3
                    ),
                });
            }
            encode_png(w, h, image::ExtendedColorType::Rgb8, f.rgb, &path)?;
            entries.push(FrameJson {
                image: Some(rel),
                mask: None,
                world_from_camera: pose_to_json(&f.world_from_camera),
            });
        }
        let frames_json = FramesJson {
            version: FRAMES_VERSION,
            frames: entries,
            depth: None,
            prompt: prompt.map(str::to_owned),
        };
        write_atomic(&self.dir.join("frames.json"), &json_bytes(&frames_json))
    }

    /// Writes the whole folder: `camera.json`, `frames.json`, masks, images and the depth.
    /// `frames.json` is written last, so a folder without it is recognisably incomplete.
    pub fn write(
        &self,
        camera: &Camera,
        frames: &[FrameRecord<'_>],
        depth: Option<(usize, &Grid<f32>, DepthKind)>,
        prompt: Option<&str>,
    ) -> Result<(), CaptureError> {
        let has_rgb = frames.iter().any(|f| f.rgb.is_some());
        let subs = [("mask", true), ("rgb", has_rgb), ("depth", depth.is_some())];
        for (sub, needed) in subs {
            if needed {
                let p = self.dir.join(sub);
                std::fs::create_dir_all(&p).map_err(|e| CaptureError::io(&p, e))?;
            }
        }
        self.write_camera(camera)?;
        let mut entries = Vec::with_capacity(frames.len());
        for (i, f) in frames.iter().enumerate() {
            let mask_rel = format!("mask/{i:03}.png");
            let bytes: Vec<u8> = f
                .mask
                .data()
                .iter()
                .map(|&b| if b { 255 } else { 0 })
                .collect();
            encode_png(
                f.mask.width(),
                f.mask.height(),
                image::ExtendedColorType::L8,
                &bytes,
                &self.dir.join(&mask_rel),
            )?;
            let image = match f.rgb {
                Some(rgb) => {
                    let rel = format!("rgb/{i:03}.png");
                    encode_png(
                        f.mask.width(),
                        f.mask.height(),
                        image::ExtendedColorType::Rgb8,
                        rgb,
                        &self.dir.join(&rel),
                    )?;
                    Some(rel)
                }
                None => None,
            };
            entries.push(FrameJson {
                image,
                mask: Some(mask_rel),
                world_from_camera: pose_to_json(&f.world_from_camera),
            });
        }
        let depth_json = match depth {
            Some((frame, values, kind)) => {
                let rel = format!("depth/{frame:03}.npy");
                write_npy_f32(&self.dir.join(&rel), values)?;
                Some(DepthJson {
                    frame,
                    file: rel,
                    kind: match kind {
                        DepthKind::Depth => "depth".into(),
                        DepthKind::Disparity => "disparity".into(),
                    },
                })
            }
            None => None,
        };
        let frames_json = FramesJson {
            version: FRAMES_VERSION,
            frames: entries,
            depth: depth_json,
            prompt: prompt.map(str::to_owned),
        };
        write_atomic(&self.dir.join("frames.json"), &json_bytes(&frames_json))
    }
}

pub(crate) fn json_bytes<T: serde::Serialize>(value: &T) -> Vec<u8> {
    // Serialising plain data structs to a Vec cannot fail.
    let mut bytes = serde_json::to_vec_pretty(value).unwrap_or_default();
    bytes.push(b'\n');
    bytes
}

impl Capture {
    /// Reads frame `i`'s RGB image as interleaved RGB8 of the camera's size (any PNG colour
    /// type is converted).
    pub fn load_rgb(&self, i: usize) -> Result<Vec<u8>, CaptureError> {
        let frames_path = self.dir.join("frames.json");
        let Some(path) = self.frames.get(i).and_then(|f| f.image.as_ref()) else {
            return Err(CaptureError::field(
                &frames_path,
                format!("frames[{i}].image"),
                "is missing; perceiving the frame needs its RGB image",
            ));
        };
        let img = image::open(path).map_err(|e| CaptureError::Image {
            path: path.clone(),
            reason: format!("cannot decode: {e}"),
        })?;
        let rgb = img.to_rgb8();
        let (w, h) = (rgb.width() as usize, rgb.height() as usize);
        let (cw, ch) = (self.camera.width(), self.camera.height());
        if (w, h) != (cw, ch) {
            return Err(CaptureError::Image {
                path: path.clone(),
                reason: format!("image is {w}x{h}, but camera.json says {cw}x{ch}"),
            });
        }
        Ok(rgb.into_raw())
    }
}

/// Writes what a perception made of a capture's images into its folder: each frame's mask as
/// `mask/NNN.png`, the relative depth of `depth`'s frame as `depth/NNN.npy` (float32), and
/// `frames.json` rewritten to name them, atomically and last. Every other field of `frames.json`
/// (images, poses, prompt, fields of newer writers) is kept as it was. `masks[i]` is frame `i`'s.
pub fn write_perception(
    dir: &Path,
    masks: &[Mask],
    depth: Option<(usize, &Grid<f32>, DepthKind)>,
) -> Result<(), CaptureError> {
    let frames_path = dir.join("frames.json");
    let mut root = read_json(&frames_path)?;
    let entries = root
        .get_mut("frames")
        .and_then(serde_json::Value::as_array_mut)
        .ok_or_else(|| CaptureError::field(&frames_path, "frames", "is not an array"))?;
    if entries.len() != masks.len() {
        return Err(CaptureError::field(
            &frames_path,
            "frames",
            format!(
                "has {} frames, {} masks to write",
                entries.len(),
                masks.len()
            ),
        ));
    }
    let mask_dir = dir.join("mask");
    std::fs::create_dir_all(&mask_dir).map_err(|e| CaptureError::io(&mask_dir, e))?;
    for (i, (entry, mask)) in entries.iter_mut().zip(masks).enumerate() {
        let rel = format!("mask/{i:03}.png");
        let bytes: Vec<u8> = mask
            .data()
            .iter()
            .map(|&b| if b { 255 } else { 0 })
            .collect();
        encode_png(
            mask.width(),
            mask.height(),
            image::ExtendedColorType::L8,
            &bytes,
            &dir.join(&rel),
        )?;
        let Some(obj) = entry.as_object_mut() else {
            return Err(CaptureError::field(
                &frames_path,
                format!("frames[{i}]"),
                "is not an object",
            ));
        };
        obj.insert("mask".into(), serde_json::Value::String(rel));
    }
    if let Some((frame, values, kind)) = depth {
        let depth_dir = dir.join("depth");
        std::fs::create_dir_all(&depth_dir).map_err(|e| CaptureError::io(&depth_dir, e))?;
        let rel = format!("depth/{frame:03}.npy");
        write_npy_f32(&dir.join(&rel), values)?;
        let spec = DepthJson {
            frame,
            file: rel,
            kind: match kind {
                DepthKind::Depth => "depth".into(),
                DepthKind::Disparity => "disparity".into(),
            },
        };
        if let Some(obj) = root.as_object_mut() {
            obj.insert(
                "depth".into(),
                serde_json::to_value(spec).unwrap_or_default(),
            );
        }
    }
    write_atomic(&frames_path, &json_bytes(&root))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn camera() -> Camera {
        Camera::new(4, 3, 5.0, 5.0, 1.5, 1.0, Distortion::from_array([0.0; 5])).unwrap()
    }

    #[test]
    fn an_images_only_folder_reads_back_with_its_images_and_poses() {
        let dir = tempfile::tempdir().unwrap();
        let rgb: Vec<Vec<u8>> = (0..2u8)
            .map(|k| (0..36u8).map(|i| i.wrapping_mul(7) ^ k).collect())
            .collect();
        let pose = |x: f64| {
            Pose::<World, CameraOptical>::from_translation_xyzw([x, 0.5, 1.0], [1.0, 0.0, 0.0, 0.0])
                .unwrap()
        };
        let frames: Vec<ImageRecord<'_>> = rgb
            .iter()
            .enumerate()
            .map(|(i, px)| ImageRecord {
                rgb: px,
                world_from_camera: pose(i as f64 * 0.1),
            })
            .collect();
        CaptureWriter::new(dir.path())
            .write_images(&camera(), &frames, None)
            .unwrap();
        let cap = load_capture(dir.path()).unwrap();
        assert_eq!(cap.frames.len(), 2);
        assert!(cap.prompt.is_none() && cap.depth.is_none());
        for (i, f) in cap.frames.iter().enumerate() {
            assert!(f.mask.is_none());
            assert_eq!(f.world_from_camera, pose(i as f64 * 0.1));
            assert_eq!(cap.load_rgb(i).unwrap(), rgb[i]);
        }
        assert!(!dir.path().join("mask").exists());
    }

    #[test]
    fn an_image_of_the_wrong_size_names_its_file() {
        let dir = tempfile::tempdir().unwrap();
        let short = [0u8; 35];
        let frames = [ImageRecord {
            rgb: &short,
            world_from_camera: Pose::identity(),
        }];
        let e = CaptureWriter::new(dir.path())
            .write_images(&camera(), &frames, None)
            .unwrap_err()
            .to_string();
        assert!(e.contains("rgb/000.png") && e.contains("35 bytes"), "{e}");
        assert!(!dir.path().join("frames.json").exists());
    }
}
