//! The ROS messages the simulated HSR publishes, built from the simulator's state: the hand
//! camera's image and camera_info, TF, the joint states and the wrist wrench. Each is the
//! inverse of what the ros-adapter reads ([`ros_adapter::convert`]); the tests read them back
//! with it.

use dlo_core::grid::Grid;
use dlo_core::pose::{Frame, Palm, Pose, World};
use hsr_sim::gripper::Gripper;
use nalgebra::{Point3, Vector3};
use ros_adapter::msg::{geometry_msgs, sensor_msgs, std_msgs};
use shm_schema::CameraIntrinsics;

/// The HSR's hand joint (`hand_motor_joint`) open and closed (rad): its gripper opens to
/// about 1.2 rad and a closed, empty hand reads about −0.8 rad.
pub const HAND_OPEN_RAD: f64 = 1.2;
/// See [`HAND_OPEN_RAD`].
pub const HAND_CLOSED_RAD: f64 = -0.8;

/// The stiffness with which the table pushes back on the fingertips (N/m): the arm gives way
/// ("light contact is permissible", thesis 4.4), so 10 mm of press (the simulated gripper's
/// `compliance_m()`, beyond which it counts a table collision) reads 20 N. The offline
/// simulator's contact model ([`hsr_sim::contact`]) uses the same.
pub const CONTACT_STIFFNESS_N_M: f64 = hsr_sim::contact::CONTACT_STIFFNESS_N_PER_M;

/// The hand's weight on the wrist sensor (N), along the world's −z: the raw wrench carries it.
pub const HAND_WEIGHT_N: f64 = 4.9;

/// A header in `frame` at `stamp` (seq 0: rosrust numbers the messages).
pub fn header(frame: &str, stamp: rosrust::Time) -> std_msgs::Header {
    std_msgs::Header {
        seq: 0,
        stamp,
        frame_id: frame.to_string(),
    }
}

/// `camera_info` of `camera`: `K`, plumb_bob `D`, `R` the identity, `P` = `[K | 0]`.
pub fn camera_info(camera: &CameraIntrinsics, header: std_msgs::Header) -> sensor_msgs::CameraInfo {
    let (fx, fy, cx, cy) = (camera.fx, camera.fy, camera.cx, camera.cy);
    sensor_msgs::CameraInfo {
        header,
        width: camera.width,
        height: camera.height,
        distortion_model: "plumb_bob".into(),
        D: camera.distortion.to_vec(),
        K: [fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0],
        R: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        P: [fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0],
        ..Default::default()
    }
}

/// An `rgb8` image of `rgb`.
pub fn image(rgb: &Grid<[u8; 3]>, header: std_msgs::Header) -> sensor_msgs::Image {
    sensor_msgs::Image {
        header,
        width: rgb.width() as u32,
        height: rgb.height() as u32,
        encoding: "rgb8".into(),
        is_bigendian: 0,
        step: 3 * rgb.width() as u32,
        data: rgb.data().iter().flatten().copied().collect(),
    }
}

/// The TF transform `parent → child` of `pose` (the child's pose in the parent).
pub fn transform<A: Frame, B: Frame>(
    parent: &str,
    child: &str,
    stamp: rosrust::Time,
    pose: &Pose<A, B>,
) -> geometry_msgs::TransformStamped {
    let t = pose.translation();
    let [x, y, z, w] = pose.rotation_xyzw();
    geometry_msgs::TransformStamped {
        header: header(parent, stamp),
        child_frame_id: child.to_string(),
        transform: geometry_msgs::Transform {
            translation: geometry_msgs::Vector3 {
                x: t.x,
                y: t.y,
                z: t.z,
            },
            rotation: geometry_msgs::Quaternion { x, y, z, w },
        },
    }
}

/// The hand's joint state: `joint` (the HSR's `hand_motor_joint`) at `position` (rad). The
/// simulator has no arm kinematics, so the arm's joints are not published.
pub fn joint_state(stamp: rosrust::Time, joint: &str, position: f64) -> sensor_msgs::JointState {
    sensor_msgs::JointState {
        header: header("", stamp),
        name: vec![joint.to_string()],
        position: vec![position],
        velocity: vec![0.0],
        effort: vec![0.0],
    }
}

/// How far the fingertips of `gripper` on the palm at `world_from_palm` press into a table top
/// at `table_height_m` (m; 0 above it).
pub fn press_depth_m(
    world_from_palm: &Pose<World, Palm>,
    gripper: &Gripper,
    table_height_m: f64,
) -> f64 {
    let tip = world_from_palm.transform_point(&Point3::new(0.0, 0.0, gripper.fingertip_offset_m));
    (table_height_m - tip.z).max(0.0)
}

/// The force on the wrist sensor (N, in the palm frame) at `world_from_palm`: the hand's
/// weight plus the table's push on the fingertips ([`CONTACT_STIFFNESS_N_M`] times the press
/// depth, along the world's +z), plus `noise`.
pub fn wrist_force(
    world_from_palm: &Pose<World, Palm>,
    press_depth_m: f64,
    noise: Vector3<f64>,
) -> Vector3<f64> {
    let world = Vector3::new(
        0.0,
        0.0,
        CONTACT_STIFFNESS_N_M * press_depth_m - HAND_WEIGHT_N,
    );
    world_from_palm.inverse().transform_vector(&world) + noise
}

/// A `WrenchStamped` of `force` (N) in `frame`, no torque.
pub fn wrench(
    frame: &str,
    stamp: rosrust::Time,
    force: Vector3<f64>,
) -> geometry_msgs::WrenchStamped {
    geometry_msgs::WrenchStamped {
        header: header(frame, stamp),
        wrench: geometry_msgs::Wrench {
            force: geometry_msgs::Vector3 {
                x: force.x,
                y: force.y,
                z: force.z,
            },
            torque: geometry_msgs::Vector3::default(),
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::UnitQuaternion;
    use ros_adapter::convert;

    #[test]
    fn the_adapter_reads_back_the_camera_info_and_the_image() {
        let camera = CameraIntrinsics {
            width: 4,
            height: 2,
            fx: 520.0,
            fy: 521.0,
            cx: 1.5,
            cy: 0.5,
            distortion: [0.1, -0.2, 0.001, 0.002, 0.03],
        };
        let info = camera_info(
            &camera,
            header("hand_camera_frame", rosrust::Time::from_nanos(7)),
        );
        assert_eq!(convert::intrinsics(&info, "/info").unwrap(), camera);
        let rgb = Grid::from_fn(4, 2, |u, v| [u as u8, v as u8, 9]);
        let msg = image(
            &rgb,
            header("hand_camera_frame", rosrust::Time::from_nanos(7)),
        );
        let view = convert::rgb8_view(&msg, "/image").unwrap();
        let back: Vec<u8> = (0..view.len()).map(|i| view.byte(i)).collect();
        assert_eq!(
            back,
            rgb.data().iter().flatten().copied().collect::<Vec<_>>()
        );
    }

    #[test]
    fn the_wrist_reads_the_hand_weight_in_the_air_and_the_table_under_the_fingertips() {
        let gripper = Gripper::default();
        // Palm pointing down (a half turn about x): palm z is the world's −z.
        let down = UnitQuaternion::from_euler_angles(std::f64::consts::PI, 0.0, 0.0);
        let palm = |z: f64| Pose::<World, Palm>::from_parts(Vector3::new(0.5, 0.0, z), down);
        let table = 0.40;
        let above = palm(table + gripper.fingertip_offset_m + 0.01);
        assert_eq!(press_depth_m(&above, &gripper, table), 0.0);
        let f = wrist_force(&above, 0.0, Vector3::zeros());
        assert!(
            (f - Vector3::new(0.0, 0.0, HAND_WEIGHT_N)).norm() < 1e-12,
            "{f}"
        );
        // 5 mm into the table: 10 N more, against the hand's weight.
        let pressing = palm(table + gripper.fingertip_offset_m - 0.005);
        let depth = press_depth_m(&pressing, &gripper, table);
        assert!((depth - 0.005).abs() < 1e-12);
        let f = wrist_force(&pressing, depth, Vector3::zeros());
        assert!((f.z - (HAND_WEIGHT_N - 10.0)).abs() < 1e-9, "{f}");
    }
}
