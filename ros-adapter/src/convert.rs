//! Between ROS messages and the graph's payloads: images, camera_info, poses, stamps, and the
//! RViz and status messages built from the graph's state. Every error names the topic and
//! field.

use dlo_core::pose::{Frame, Pose};
use dlo_ipc::convert::{camera_from_wire, pose_to_wire, spline_from_state};
use nalgebra::Isometry3;
use shm_schema::services::{MAX_IMAGE_HEIGHT, MAX_IMAGE_WIDTH};
use shm_schema::{CameraIntrinsics, Pose7, SplineState};

use crate::msg::{diagnostic_msgs, geometry_msgs, sensor_msgs, std_msgs, visualization_msgs};

/// A ROS message that the adapter cannot use.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{topic}: `{field}` {reason}")]
pub struct BadMessage {
    /// The topic it came on.
    pub topic: String,
    /// The field.
    pub field: &'static str,
    /// What is wrong.
    pub reason: String,
}

fn bad(topic: &str, field: &'static str, reason: impl Into<String>) -> BadMessage {
    BadMessage {
        topic: topic.to_string(),
        field,
        reason: reason.into(),
    }
}

/// A ROS time in nanoseconds.
pub fn stamp_ns(t: &rosrust::Time) -> i64 {
    t.nanos()
}

/// An image's pixels read as packed RGB8, row-major (the graph's encoding), without copying.
#[derive(Debug, Clone, Copy)]
pub struct Rgb8View<'a> {
    data: &'a [u8],
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    step: usize,
    bgr: bool,
}

impl Rgb8View<'_> {
    /// Bytes of the packed RGB8 image.
    pub fn len(&self) -> usize {
        self.width as usize * self.height as usize * 3
    }

    /// Whether the image has no pixels (never, for a checked image).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Byte `i` of the packed RGB8 image (row, column, channel), `i < len()`.
    pub fn byte(&self, i: usize) -> u8 {
        let row_len = self.width as usize * 3;
        let (row, rest) = (i / row_len, i % row_len);
        let channel = rest % 3;
        let channel = if self.bgr { 2 - channel } else { channel };
        self.data[row * self.step + rest - rest % 3 + channel]
    }

    /// The packed RGB8 image as one slice, where the message's bytes already are that: `rgb8`
    /// with rows of exactly `3 × width` bytes. `None` for `bgr8` or padded rows; then
    /// [`bytes`](Self::bytes) converts.
    pub fn packed(&self) -> Option<&[u8]> {
        let len = self.len();
        (!self.bgr && self.step == self.width as usize * 3).then(|| &self.data[..len])
    }

    /// The packed RGB8 image's bytes in order, the same as [`byte`](Self::byte) for `0..len()`
    /// but row by row, without a division per byte.
    pub fn bytes(&self) -> impl Iterator<Item = u8> + '_ {
        let row_len = self.width as usize * 3;
        let bgr = self.bgr;
        (0..self.height as usize).flat_map(move |row| {
            let start = row * self.step;
            self.data[start..start + row_len]
                .chunks_exact(3)
                .flat_map(move |p| {
                    if bgr {
                        [p[2], p[1], p[0]]
                    } else {
                        [p[0], p[1], p[2]]
                    }
                })
        })
    }
}

/// The pixels of `image` (from `topic`) as RGB8: `rgb8` as it is, `bgr8` with red and blue
/// swapped, rows of `step` bytes; at most the graph's frame size.
pub fn rgb8_view<'a>(
    image: &'a sensor_msgs::Image,
    topic: &str,
) -> Result<Rgb8View<'a>, BadMessage> {
    let bgr = match image.encoding.as_str() {
        "rgb8" => false,
        "bgr8" => true,
        other => {
            return Err(bad(
                topic,
                "encoding",
                format!("is `{other}` (the adapter takes rgb8 or bgr8)"),
            ))
        }
    };
    let (w, h) = (image.width as usize, image.height as usize);
    if w == 0 || h == 0 || w > MAX_IMAGE_WIDTH || h > MAX_IMAGE_HEIGHT {
        return Err(bad(
            topic,
            "width",
            format!("{w} x {h} is not 1 x 1 to {MAX_IMAGE_WIDTH} x {MAX_IMAGE_HEIGHT}"),
        ));
    }
    let step = image.step as usize;
    if step < w * 3 {
        return Err(bad(topic, "step", format!("{step} < 3 x width {w}")));
    }
    if image.data.len() < step * (h - 1) + w * 3 {
        return Err(bad(
            topic,
            "data",
            format!("{} bytes for {h} rows of {step}", image.data.len()),
        ));
    }
    Ok(Rgb8View {
        data: &image.data,
        width: image.width,
        height: image.height,
        step,
        bgr,
    })
}

/// The graph's intrinsics from a `camera_info` (from `topic`): `K`'s focal lengths and
/// principal point, `D` as plumb_bob `[k1, k2, p1, p2, k3]` (no `D` or all zeros: rectified).
pub fn intrinsics(
    info: &sensor_msgs::CameraInfo,
    topic: &str,
) -> Result<CameraIntrinsics, BadMessage> {
    let k = &info.K;
    let d = &info.D;
    let distortion = match (info.distortion_model.as_str(), d.len()) {
        (_, 0) => [0.0; 5],
        ("plumb_bob", 5) => [d[0], d[1], d[2], d[3], d[4]],
        (model, n) => {
            return Err(bad(
                topic,
                "D",
                format!("{n} coefficients of model `{model}` (the method takes plumb_bob with 5)"),
            ))
        }
    };
    if k[1] != 0.0 || k[3] != 0.0 || k[6] != 0.0 || k[7] != 0.0 || k[8] != 1.0 {
        return Err(bad(
            topic,
            "K",
            "is not a pinhole matrix [fx 0 cx; 0 fy cy; 0 0 1]",
        ));
    }
    let camera = CameraIntrinsics {
        width: info.width,
        height: info.height,
        fx: k[0],
        fy: k[4],
        cx: k[2],
        cy: k[5],
        distortion,
    };
    camera_from_wire(&camera).map_err(|e| bad(topic, "K", e.to_string()))?;
    Ok(camera)
}

/// A TF transform as the graph's pose, its rotation canonical (unit to rounding, so every
/// reader's check passes).
pub fn pose7<A: Frame, B: Frame>(iso: &Isometry3<f64>) -> Pose7 {
    pose_to_wire(&Pose::<A, B>::from_isometry(*iso).canonical())
}

/// A ROS pose from the graph's.
pub fn ros_pose(p: &Pose7) -> geometry_msgs::Pose {
    let [x, y, z] = p.translation;
    let [qx, qy, qz, qw] = p.rotation_xyzw;
    geometry_msgs::Pose {
        position: geometry_msgs::Point { x, y, z },
        orientation: geometry_msgs::Quaternion {
            x: qx,
            y: qy,
            z: qz,
            w: qw,
        },
    }
}

/// A header in `frame` at `stamp`.
pub fn header(frame: &str, stamp: rosrust::Time) -> std_msgs::Header {
    std_msgs::Header {
        seq: 0,
        stamp,
        frame_id: frame.to_string(),
    }
}

/// How many points the spline's LINE_STRIP has (equally spaced in arc length).
pub const SPLINE_POINTS: usize = 100;

/// RViz markers of a spline state, in `frame`: the spline as a LINE_STRIP (namespace
/// `spline`, [`SPLINE_POINTS`] points equally spaced in arc length, 3 mm wide, red) and its
/// control points as a SPHERE_LIST (namespace `control_points`, 8 mm, yellow). `None` for a
/// state without a usable spline.
pub fn spline_markers(
    state: &SplineState,
    frame: &str,
    stamp: rosrust::Time,
) -> Option<visualization_msgs::MarkerArray> {
    let spline = spline_from_state(state).ok()?;
    let point = |p: nalgebra::Point3<f64>| geometry_msgs::Point {
        x: p.x,
        y: p.y,
        z: p.z,
    };
    let marker =
        |ns: &str, kind: i32, size: f64, rgb: [f32; 3], points| visualization_msgs::Marker {
            header: header(frame, stamp),
            ns: ns.to_string(),
            id: 0,
            type_: kind,
            action: visualization_msgs::Marker::ADD as i32,
            pose: ros_pose(&Pose7::IDENTITY),
            scale: geometry_msgs::Vector3 {
                x: size,
                y: size,
                z: size,
            },
            color: std_msgs::ColorRGBA {
                r: rgb[0],
                g: rgb[1],
                b: rgb[2],
                a: 1.0,
            },
            points,
            ..Default::default()
        };
    let line = spline
        .resample_n(SPLINE_POINTS)
        .into_iter()
        .map(|u| point(spline.point(u)))
        .collect();
    let control = spline.control_points().iter().map(|p| point(*p)).collect();
    Some(visualization_msgs::MarkerArray {
        markers: vec![
            marker(
                "spline",
                visualization_msgs::Marker::LINE_STRIP as i32,
                0.003,
                [1.0, 0.0, 0.0],
                line,
            ),
            marker(
                "control_points",
                visualization_msgs::Marker::SPHERE_LIST as i32,
                0.008,
                [1.0, 0.8, 0.0],
                control,
            ),
        ],
    })
}

/// The grasp pose of a spline state, if it has a valid grasp and the quality gate accepted
/// it: a refused estimate's grasp (status `Rejected`) is never one, not even on RViz.
pub fn grasp_pose(
    state: &SplineState,
    frame: &str,
    stamp: rosrust::Time,
) -> Option<geometry_msgs::PoseStamped> {
    let accepted = matches!(
        state.status(),
        Ok(shm_schema::SplineStatus::Initialised | shm_schema::SplineStatus::Refined)
    );
    (accepted && state.grasp.is_valid()).then(|| geometry_msgs::PoseStamped {
        header: header(frame, stamp),
        pose: ros_pose(&state.grasp.world_from_palm),
    })
}

/// RViz: the camera poses of the views sent into the graph (`world_from_camera` of each
/// frame, in order) as a PoseArray in `frame`, stamped with the latest view's capture.
pub fn view_poses(
    world_from_camera: &[Pose7],
    frame: &str,
    stamp: rosrust::Time,
) -> geometry_msgs::PoseArray {
    geometry_msgs::PoseArray {
        header: header(frame, stamp),
        poses: world_from_camera.iter().map(ros_pose).collect(),
    }
}

/// The adapter's status as a one-entry DiagnosticArray: name `dlograsp/ros-adapter`, level OK
/// or ERROR (in the safe state), the message, and `values` as key–value pairs.
pub fn status(
    stamp: rosrust::Time,
    safe_state: bool,
    message: &str,
    values: &[(&str, String)],
) -> diagnostic_msgs::DiagnosticArray {
    let level = if safe_state {
        diagnostic_msgs::DiagnosticStatus::ERROR
    } else {
        diagnostic_msgs::DiagnosticStatus::OK
    };
    diagnostic_msgs::DiagnosticArray {
        header: header("", stamp),
        status: vec![diagnostic_msgs::DiagnosticStatus {
            level,
            name: "dlograsp/ros-adapter".into(),
            message: message.into(),
            hardware_id: "hsrb".into(),
            values: values
                .iter()
                .map(|(k, v)| diagnostic_msgs::KeyValue {
                    key: (*k).into(),
                    value: v.clone(),
                })
                .collect(),
        }],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn image(encoding: &str, w: u32, h: u32, step: u32) -> sensor_msgs::Image {
        sensor_msgs::Image {
            encoding: encoding.into(),
            width: w,
            height: h,
            step,
            data: (0..(step * h) as usize).map(|i| i as u8).collect(),
            ..Default::default()
        }
    }

    #[test]
    fn rgb8_and_bgr8_read_as_rgb8_with_row_padding_skipped() {
        // 2 x 2, rows of 8 bytes (2 of padding): bytes 0..8, 8..16.
        let rgb = image("rgb8", 2, 2, 8);
        let v = rgb8_view(&rgb, "/cam").unwrap();
        let bytes: Vec<u8> = (0..v.len()).map(|i| v.byte(i)).collect();
        assert_eq!(bytes, [0, 1, 2, 3, 4, 5, 8, 9, 10, 11, 12, 13]);
        assert_eq!(v.bytes().collect::<Vec<u8>>(), bytes);
        assert_eq!(v.packed(), None, "padded rows are not one slice");
        let bgr = image("bgr8", 2, 2, 8);
        let v = rgb8_view(&bgr, "/cam").unwrap();
        let bytes: Vec<u8> = (0..v.len()).map(|i| v.byte(i)).collect();
        assert_eq!(bytes, [2, 1, 0, 5, 4, 3, 10, 9, 8, 13, 12, 11]);
        assert_eq!(v.bytes().collect::<Vec<u8>>(), bytes);
        assert_eq!(v.packed(), None, "bgr8 is converted");
        let bgr = image("bgr8", 2, 2, 6);
        let v = rgb8_view(&bgr, "/cam").unwrap();
        assert_eq!(
            v.bytes().collect::<Vec<u8>>(),
            [2, 1, 0, 5, 4, 3, 8, 7, 6, 11, 10, 9]
        );
        assert_eq!(v.packed(), None);
    }

    #[test]
    fn packed_rgb8_is_the_message_bytes_up_to_the_image() {
        // Rows of exactly 3 x width; a longer buffer than the image is cut to the image.
        let mut rgb = image("rgb8", 2, 2, 6);
        rgb.data.extend([99, 98]);
        let v = rgb8_view(&rgb, "/cam").unwrap();
        let expected: Vec<u8> = (0..12).collect();
        assert_eq!(v.packed(), Some(&expected[..]));
        assert_eq!(v.bytes().collect::<Vec<u8>>(), expected);
    }

    #[test]
    fn bad_images_name_the_topic_and_field() {
        let e = rgb8_view(&image("mono8", 2, 2, 2), "/cam").unwrap_err();
        assert_eq!(
            e.to_string(),
            "/cam: `encoding` is `mono8` (the adapter takes rgb8 or bgr8)"
        );
        assert_eq!(
            rgb8_view(&image("rgb8", 2, 2, 5), "/c").unwrap_err().field,
            "step"
        );
        let mut short = image("rgb8", 2, 2, 6);
        short.data.pop();
        assert_eq!(rgb8_view(&short, "/c").unwrap_err().field, "data");
        assert_eq!(
            rgb8_view(&image("rgb8", 641, 1, 1923), "/c")
                .unwrap_err()
                .field,
            "width"
        );
        assert_eq!(
            rgb8_view(&image("rgb8", 0, 1, 0), "/c").unwrap_err().field,
            "width"
        );
    }

    fn info(d: Vec<f64>) -> sensor_msgs::CameraInfo {
        sensor_msgs::CameraInfo {
            width: 640,
            height: 480,
            distortion_model: "plumb_bob".into(),
            D: d,
            K: [520.0, 0.0, 320.5, 0.0, 521.0, 240.5, 0.0, 0.0, 1.0],
            ..Default::default()
        }
    }

    #[test]
    fn camera_info_gives_k_and_d() {
        let c = intrinsics(&info(vec![0.1, -0.2, 0.001, 0.002, 0.03]), "/info").unwrap();
        assert_eq!((c.width, c.height), (640, 480));
        assert_eq!((c.fx, c.fy, c.cx, c.cy), (520.0, 521.0, 320.5, 240.5));
        assert_eq!(c.distortion, [0.1, -0.2, 0.001, 0.002, 0.03]);
        assert_eq!(
            intrinsics(&info(vec![]), "/info").unwrap().distortion,
            [0.0; 5]
        );
    }

    #[test]
    fn bad_camera_info_names_the_field() {
        let e = intrinsics(&info(vec![0.0; 8]), "/info").unwrap_err();
        assert_eq!(e.field, "D");
        assert!(
            e.to_string().starts_with("/info: `D` 8 coefficients"),
            "{e}"
        );
        let mut skew = info(vec![]);
        skew.K[1] = 0.5;
        assert_eq!(intrinsics(&skew, "/info").unwrap_err().field, "K");
        let mut zero = info(vec![]);
        zero.K[0] = 0.0;
        assert_eq!(intrinsics(&zero, "/info").unwrap_err().field, "K");
    }

    #[test]
    fn markers_follow_the_spline_and_the_grasp_is_its_palm_pose() {
        let ctrl: Vec<[f64; 3]> = (0..6).map(|i| [0.1 * i as f64, 0.0, 0.4]).collect();
        let knots = [0.0, 0.0, 0.0, 0.0, 1.0 / 3.0, 2.0 / 3.0, 1.0, 1.0, 1.0, 1.0];
        let mut state = SplineState::from_parts(&knots, &ctrl).unwrap();
        let stamp = rosrust::Time::from_nanos(5);
        let m = spline_markers(&state, "map", stamp).unwrap();
        let line = &m.markers[0];
        assert_eq!(line.type_, visualization_msgs::Marker::LINE_STRIP as i32);
        assert_eq!(line.header.frame_id, "map");
        assert_eq!(line.points.len(), SPLINE_POINTS);
        // A clamped spline starts and ends at its end control points; collinear ones keep it
        // on the line.
        let (first, last) = (&line.points[0], &line.points[SPLINE_POINTS - 1]);
        assert!((first.x - 0.0).abs() < 1e-12 && (last.x - 0.5).abs() < 1e-12);
        assert!(line
            .points
            .iter()
            .all(|p| p.y.abs() < 1e-12 && (p.z - 0.4).abs() < 1e-12));
        assert_eq!(m.markers[1].points.len(), 6);
        assert_eq!(grasp_pose(&state, "map", stamp), None);
        let mut palm = Pose7::IDENTITY;
        palm.translation = [0.25, 0.0, 0.5];
        state.grasp = shm_schema::GraspState::new([0.25, 0.0, 0.4], 0.0, palm, palm);
        let g = grasp_pose(&state, "map", stamp).unwrap();
        assert_eq!((g.pose.position.x, g.pose.position.z), (0.25, 0.5));
        // A refused estimate shows its spline, never its grasp.
        state.status = shm_schema::SplineStatus::Rejected.as_u32();
        assert!(spline_markers(&state, "map", stamp).is_some());
        assert_eq!(grasp_pose(&state, "map", stamp), None);
        assert!(spline_markers(&SplineState::EMPTY, "map", stamp).is_none());
    }
}
