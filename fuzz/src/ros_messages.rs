//! What the robot sends over ROS, through the ros-adapter's state machine
//! (`ros_adapter::machine::Machine`, the protocol without I/O): TF, `camera_info`, images,
//! joint states, the wrist wrench, the run-stop, the goal bridge's results, motion commands
//! from the graph, and the passing of time. Settings are the golden run's graph file's (the
//! HSR's defaults).
//!
//! Input: a sequence of events, decoded with `arbitrary` (each value drawn either near a
//! plausible one or raw). Whatever the sequence, nothing panics, and the adapter's safety holds:
//! * every hand goal it sends lies in the workspace box and at most `max_step_m` from the palm
//!   it last reported;
//! * once in the safe state it stays there and sends no goal or gripper command again;
//! * every frame it publishes has a finite camera pose and the intrinsics of a valid camera;
//! * an image it accepts can be read as RGB8 at every index below its length.

use std::sync::OnceLock;

use arbitrary::{Result, Unstructured};
use dlo_graph::GraphConfig;
use ros_adapter::convert::rgb8_view;
use ros_adapter::machine::{Action, Image, Machine, Settings};
use ros_adapter::msg::{geometry_msgs, sensor_msgs, tf2_msgs};
use shm_schema::{MotionCommand, MotionKind, Pose7};

/// The golden run's graph file.
const GRAPH: &str = include_str!("../../tests/golden/run/graph.toml");

fn settings() -> &'static Settings {
    static SETTINGS: OnceLock<Settings> = OnceLock::new();
    SETTINGS.get_or_init(|| {
        let config = GraphConfig::from_toml_str(GRAPH, std::path::Path::new("graph.toml"))
            .expect("the golden graph file parses");
        ros_adapter::node::settings(&config)
    })
}

/// The clocks the driver would read.
struct Clock {
    mono_ns: u64,
    ros_ns: i64,
}

fn float(u: &mut Unstructured<'_>, near: f64) -> Result<f64> {
    Ok(match u.int_in_range(0..=3u8)? {
        0 => near,
        1 => near + f64::from(u.arbitrary::<i16>()?) * 1e-3,
        2 => f64::from(u.arbitrary::<f32>()?),
        _ => u.arbitrary::<f64>()?,
    })
}

fn name(u: &mut Unstructured<'_>, s: &Settings) -> Result<String> {
    let known = [
        s.map_frame.as_str(),
        s.palm_frame.as_str(),
        s.camera_frame.as_str(),
        "odom",
        "base_footprint",
        "",
    ];
    Ok(match u.int_in_range(0..=7u8)? {
        i @ 0..=5 => known[i as usize].to_string(),
        6 => format!("/{}", known[u.choose_index(known.len())?]),
        _ => u.arbitrary::<String>()?,
    })
}

fn stamp(u: &mut Unstructured<'_>, clock: &Clock) -> Result<rosrust::Time> {
    Ok(if u.ratio(7u8, 8u8)? {
        let delta_ns = i64::from(u.arbitrary::<i32>()?) * 1_000;
        rosrust::Time::from_nanos((clock.ros_ns + delta_ns).max(0))
    } else {
        rosrust::Time {
            sec: u.arbitrary()?,
            nsec: u.arbitrary()?,
        }
    })
}

fn rotation(u: &mut Unstructured<'_>) -> Result<[f64; 4]> {
    if u.ratio(3u8, 4u8)? {
        let a = f64::from(u.arbitrary::<i16>()?) * 1e-4;
        let (x, y, z) = (
            f64::from(u.arbitrary::<i8>()?),
            f64::from(u.arbitrary::<i8>()?),
            f64::from(u.arbitrary::<i8>()?),
        );
        let n = (x * x + y * y + z * z).sqrt();
        if n == 0.0 {
            return Ok([0.0, 0.0, 0.0, 1.0]);
        }
        let s = a.sin() / n;
        Ok([x * s, y * s, z * s, a.cos()])
    } else {
        Ok([
            u.arbitrary()?,
            u.arbitrary()?,
            u.arbitrary()?,
            u.arbitrary()?,
        ])
    }
}

fn tf(u: &mut Unstructured<'_>, s: &Settings, clock: &Clock) -> Result<tf2_msgs::TFMessage> {
    let n = u.int_in_range(0..=4u8)?;
    let mut msg = tf2_msgs::TFMessage::default();
    for _ in 0..n {
        let mut t = geometry_msgs::TransformStamped::default();
        t.header.frame_id = name(u, s)?;
        t.child_frame_id = name(u, s)?;
        t.header.stamp = stamp(u, clock)?;
        let tr = &mut t.transform.translation;
        tr.x = float(u, 0.3)?;
        tr.y = float(u, 0.0)?;
        tr.z = float(u, 0.9)?;
        let [x, y, z, w] = rotation(u)?;
        let r = &mut t.transform.rotation;
        (r.x, r.y, r.z, r.w) = (x, y, z, w);
        msg.transforms.push(t);
    }
    Ok(msg)
}

fn size(u: &mut Unstructured<'_>) -> Result<(u32, u32)> {
    Ok(match u.int_in_range(0..=3u8)? {
        0 => (640, 480),
        1 => (
            u32::from(u.arbitrary::<u8>()?),
            u32::from(u.arbitrary::<u8>()?),
        ),
        2 => (
            u32::from(u.arbitrary::<u16>()?),
            u32::from(u.arbitrary::<u16>()?),
        ),
        _ => (u.arbitrary()?, u.arbitrary()?),
    })
}

fn camera_info(u: &mut Unstructured<'_>, clock: &Clock) -> Result<sensor_msgs::CameraInfo> {
    let mut info = sensor_msgs::CameraInfo::default();
    info.header.stamp = stamp(u, clock)?;
    (info.width, info.height) = size(u)?;
    info.distortion_model = match u.int_in_range(0..=2u8)? {
        0 => "plumb_bob".into(),
        1 => "rational_polynomial".into(),
        _ => u.arbitrary()?,
    };
    let n = u.int_in_range(0..=8u8)?;
    info.D = (0..n).map(|_| float(u, 0.0)).collect::<Result<_>>()?;
    let pinhole = [
        float(u, 525.0)?,
        0.0,
        float(u, 319.5)?,
        0.0,
        float(u, 525.0)?,
        float(u, 239.5)?,
        0.0,
        0.0,
        1.0,
    ];
    let mut k = pinhole;
    if u.ratio(1u8, 4u8)? {
        for v in &mut k {
            *v = float(u, *v)?;
        }
    }
    info.K = k;
    Ok(info)
}

fn image(u: &mut Unstructured<'_>, clock: &Clock) -> Result<sensor_msgs::Image> {
    let mut msg = sensor_msgs::Image::default();
    msg.header.stamp = stamp(u, clock)?;
    (msg.width, msg.height) = size(u)?;
    msg.encoding = match u.int_in_range(0..=3u8)? {
        0 => "rgb8".into(),
        1 => "bgr8".into(),
        2 => "mono8".into(),
        _ => u.arbitrary()?,
    };
    let row = msg.width as u64 * 3;
    msg.step = match u.int_in_range(0..=2u8)? {
        0 => u32::try_from(row).unwrap_or(u32::MAX),
        1 => u32::try_from(row)
            .unwrap_or(u32::MAX)
            .saturating_add(u.arbitrary::<u8>()?.into()),
        _ => u.arbitrary()?,
    };
    // At most one 640 x 480 frame with a padded row or two: more only tests the allocator.
    let wanted = u64::from(msg.step) * u64::from(msg.height.saturating_sub(1)) + row;
    let len = match u.int_in_range(0..=2u8)? {
        0 => wanted,
        1 => wanted.saturating_sub(u64::from(u.arbitrary::<u8>()?)),
        _ => u64::from(u.arbitrary::<u16>()?),
    }
    .min(1_000_000);
    msg.data = vec![0; len as usize];
    let fill = u.bytes(u.len().min(msg.data.len()).min(64))?;
    msg.data[..fill.len()].copy_from_slice(fill);
    Ok(msg)
}

fn command(u: &mut Unstructured<'_>, clock: &Clock) -> Result<MotionCommand> {
    let kind = match u.int_in_range(0..=3u8)? {
        0 => MotionKind::Move.as_u32(),
        1 => MotionKind::Grasp.as_u32(),
        2 => MotionKind::Stop.as_u32(),
        _ => u.arbitrary()?,
    };
    let pose = Pose7 {
        translation: [float(u, 0.5)?, float(u, 0.0)?, float(u, 0.8)?],
        rotation_xyzw: rotation(u)?,
    };
    let deadline = clock.mono_ns + u64::from(u.arbitrary::<u32>()?) * 1_000;
    let mut c = MotionCommand::new(
        u.arbitrary()?,
        clock.mono_ns,
        MotionKind::Move,
        pose,
        deadline,
    );
    c.kind = kind;
    if u.ratio(1u8, 16u8)? {
        c.schema_version = u.arbitrary()?;
    }
    Ok(c)
}

/// Checks the adapter's promises on the actions of one event.
fn check(
    s: &Settings,
    machine: &Machine,
    was_safe: bool,
    last_palm: Option<Pose7>,
    out: &[Action],
) {
    if was_safe {
        assert!(machine.safe_state().is_some(), "the safe state was left");
    }
    let mut safe = was_safe;
    for action in out {
        match action {
            Action::Goal {
                world_from_palm, ..
            } => {
                assert!(!safe, "a goal after the safe state");
                let t = world_from_palm.translation;
                let l = &s.limits;
                assert!(
                    (0..3).all(|i| l.workspace_min[i] <= t[i] && t[i] <= l.workspace_max[i]),
                    "a goal outside the workspace: {t:?}"
                );
                let palm = last_palm.expect("a goal before any reported palm");
                let step = (0..3)
                    .map(|i| (t[i] - palm.translation[i]).powi(2))
                    .sum::<f64>()
                    .sqrt();
                assert!(step <= l.max_step_m, "a goal {step} m away");
            }
            Action::Gripper { .. } => assert!(!safe, "a gripper command after the safe state"),
            Action::Frame(h) => {
                assert!(h.world_from_camera.is_finite());
                dlo_ipc::convert::camera_from_wire(&h.camera).expect("a frame's camera is valid");
            }
            Action::SafeState { reason, .. } => {
                assert!(!reason.is_empty());
                safe = true;
            }
            Action::State(_) => {}
        }
    }
}

fn events(u: &mut Unstructured<'_>) -> Result<()> {
    let s = settings();
    let mut clock = Clock {
        mono_ns: 1_000_000_000,
        ros_ns: 1_700_000_000_000_000_000,
    };
    let mut machine = Machine::new(s.clone(), clock.mono_ns, clock.ros_ns);
    let mut out = Vec::new();
    let mut palm: Option<Pose7> = None;
    while !u.is_empty() {
        let was_safe = machine.safe_state().is_some();
        out.clear();
        match u.int_in_range(0..=10u8)? {
            0 => {
                let msg = tf(u, s, &clock)?;
                for e in machine.on_tf(&msg, u.arbitrary()?) {
                    assert!(!e.to_string().is_empty());
                }
            }
            1 => {
                if let Err(e) = machine.on_camera_info(&camera_info(u, &clock)?) {
                    crate::assert_names(&e, &[&s.camera_info_topic]);
                }
            }
            2 => {
                let msg = image(u, &clock)?;
                if let Ok(view) = rgb8_view(&msg, &s.image_topic) {
                    let len = view.len();
                    assert!(len > 0);
                    for i in [0, len / 3, len / 2, len - 1] {
                        let _ = view.byte(i);
                    }
                }
                let image = Image {
                    msg,
                    received_mono_ns: clock.mono_ns,
                    received_ros_ns: clock.ros_ns,
                };
                if let Err(e) = machine.on_image(image) {
                    crate::assert_names(&e, &[&s.image_topic]);
                }
            }
            3 => {
                let mut msg = sensor_msgs::JointState::default();
                let n = u.int_in_range(0..=3u8)?;
                for _ in 0..n {
                    msg.name.push(if u.arbitrary()? {
                        s.gripper_joint.clone()
                    } else {
                        u.arbitrary()?
                    });
                }
                let m = u.int_in_range(0..=3u8)?;
                for _ in 0..m {
                    msg.position.push(float(u, 0.5)?);
                }
                let _ = machine.on_joint_states(&msg, clock.mono_ns);
            }
            4 => {
                let mut msg = geometry_msgs::WrenchStamped::default();
                msg.header.stamp = stamp(u, &clock)?;
                let f = &mut msg.wrench.force;
                (f.x, f.y, f.z) = (float(u, 0.0)?, float(u, 0.0)?, float(u, -9.0)?);
                let _ = machine.on_wrench(&msg, clock.mono_ns, &mut out);
            }
            5 => machine.on_runstop(u.arbitrary()?, "/runstop", &mut out),
            6 => machine.on_goal_result(u.arbitrary()?, clock.ros_ns, &mut out),
            7 => machine.on_gripper_result(u.arbitrary()?, clock.ros_ns, &mut out),
            8 => {
                let c = command(u, &clock)?;
                if machine.accepts_commands() {
                    machine.on_command(&c, &mut out);
                }
            }
            9 => machine.on_master_lost("fuzz", &mut out),
            _ => {
                let step_ns = u64::from(u.arbitrary::<u32>()?) * 100;
                clock.mono_ns += step_ns;
                clock.ros_ns += step_ns as i64;
                machine.tick(clock.mono_ns, &mut out);
            }
        }
        check(s, &machine, was_safe, palm, &out);
        for action in &out {
            if let Action::State(state) = action {
                palm = Some(state.world_from_palm);
            }
        }
        let (_, message, _) = machine.status();
        assert!(!message.is_empty());
    }
    Ok(())
}

/// One input.
pub fn run(data: &[u8]) {
    let _ = events(&mut Unstructured::new(data));
}
