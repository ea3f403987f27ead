//! hsr-ros-sim: the built-in HSR simulator served on the HSR's ROS 1 topics, so that the whole
//! graph runs through the ros-adapter exactly as on the robot (`[robot] source = "ros-sim"`,
//! `dlograsp run --ros`).
//!
//! It owns the same robot model, gripper and scene as `sim-robot` and `camera-capture`, and
//! draws its errors from the same random stream in the same order, so an episode on ROS moves
//! the robot as the episode in shared memory does. On ROS it behaves like the HSR with the goal
//! bridge (`ros-adapter/bridge/hsr_goal_bridge.py`):
//!
//! | out | what |
//! |---|---|
//! | `[ros] image_topic`, `camera_info_topic` | the hand camera, rendered at the *true* camera pose of the instant (true palm × the episode's true hand–eye mounting) with the true intrinsics (`hsr_sim::episode::true_camera`), `rgb8`, at `camera_hz` (or as fast as it renders); `camera_info` carries the nominal intrinsics |
//! | `/tf`, `/tf_static` | `map → odom → base_footprint → hand_palm_link` at `tf_hz`: the pose the robot *believes* (drift and arm error); `hand_palm_link → hand_camera_frame` static, the nominal mounting |
//! | `[ros] joint_states_topic` | the hand joint (`[ros] gripper_joint`), opening and closing with the gripper |
//! | `[ros] wrench_topic` | the wrist force: the hand's weight, the table's push on the fingertips, sensor noise |
//! | `[ros] runstop_topic` | the run-stop, 10 Hz; pressed (latched) by a `true` on [`RUNSTOP_PRESS_TOPIC`] |
//! | `[ros] hand_goal_result_topic`, `gripper_result_topic` | `true` when a goal is reached / the gripper has moved, `false` when refused (out of reach, run-stop) or abandoned |
//!
//! In: hand goals (`geometry_msgs/PoseStamped` of the palm in `map`, the header's seq naming
//! the command) on `[ros] hand_goal_topic`, carried out along a minimum-jerk path at
//! `speed_m_s` ([`motion`]); gripper commands (`std_msgs/Bool`, `true` close) on
//! `[ros] gripper_topic`, taking `gripper_ms`.
//!
//! It also writes the simulator's ground truth into the graph's shared memory, as `sim-robot`
//! and `camera-capture` do: the true palm after each goal and the grasp verdict
//! ([`shm_schema::services::SIM_ROBOT_TRUTH`], id = the goal's seq), and the true camera pose of
//! every image ([`shm_schema::TruthKind::CameraImage`], found by its capture instant), which
//! only the emulated perception, the recorder and the report read.
#![warn(missing_docs)]

pub mod messages;
pub mod motion;

use std::sync::{Arc, Mutex};
use std::time::Duration;

use crossbeam_channel::{Receiver, Sender};
use dlo_core::grid::Grid;
use dlo_core::pose::{CameraOptical, Palm, Pose, World};
use dlo_graph::config::{RobotSection, RosSimSection};
use dlo_graph::{GraphConfig, MissingSim};
use dlo_ipc::convert::{camera_to_wire, pose_to_wire};
use dlo_ipc::{monotonic_ns, GraphError, GraphNode, Notify, PortError, WakeError};
use hsr_sim::episode::{stream_seed, true_camera, ROBOT_STREAM, WRENCH_STREAM};
use hsr_sim::gripper::Gripper;
use hsr_sim::layout::Scene;
use hsr_sim::render::Renderer;
use hsr_sim::rig::{hand_camera_scaled, Rig};
use hsr_sim::robot::{RobotSpec, SimRobot};
use iceoryx2::port::publisher::Publisher as ShmPublisher;
use iceoryx2::service::ipc;
use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use ros_adapter::msg::{geometry_msgs, sensor_msgs, std_msgs, tf2_msgs};
use ros_adapter::ros_node::{self, RosError};
use shm_schema::services::{self, SIM_CAMERA_TRUTH, SIM_ROBOT_TRUTH};
use shm_schema::{SchemaError, SimTruth, TruthKind};

use crate::messages::{HAND_CLOSED_RAD, HAND_OPEN_RAD};
use crate::motion::{Kinematics, Palms};

/// The node's name in the graph.
pub const NAME: &str = "hsr-ros-sim";
/// Its ROS node name.
pub const ROS_NODE: &str = "hsr_ros_sim";
/// The wrist sensor's frame.
pub const WRENCH_FRAME: &str = "wrist_ft_sensor_frame";
/// Where a test or a user presses the simulated run-stop (`std_msgs/Bool`, `true`).
pub const RUNSTOP_PRESS_TOPIC: &str = "/hsr_ros_sim/press_runstop";
/// The noise of the wrist force sensor (N, per axis, 1 σ): the offline simulator's
/// ([`hsr_sim::contact::WRIST_NOISE_N`]).
pub const WRENCH_NOISE_N: f64 = hsr_sim::contact::WRIST_NOISE_N;
/// How often the joint states, the wrench and the run-stop are published (ns).
const RUNSTOP_PERIOD_NS: u64 = 100_000_000;
/// How long after a run-stop press the goal in progress is reported aborted (ns).
const ABORT_DELAY_NS: u64 = 200_000_000;
/// The longest the main loop sleeps (ns).
const MAX_WAIT_NS: u64 = 5_000_000;

/// The simulator on ROS could not run.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// The graph file does not ask for it.
    #[error("hsr-ros-sim serves `[robot] source = \"ros-sim\"`; this graph's robot is another")]
    NotRosSim,
    /// The simulation needs `[sim]`.
    #[error(transparent)]
    MissingSim(#[from] MissingSim),
    /// The scene or the robot model of `[sim]` is not one.
    #[error(transparent)]
    Setup(sim_robot::SimRobotError),
    /// Joining the master, advertising or subscribing failed.
    #[error(transparent)]
    Ros(#[from] RosError),
    /// The camera thread could not start.
    #[error("cannot start the camera thread")]
    Thread(#[source] std::io::Error),
    /// The camera thread ended (its renderer failed): the simulated camera is gone.
    #[error("the simulated hand camera stopped")]
    CameraStopped,
    /// The node could not be created.
    #[error(transparent)]
    Node(#[from] GraphError),
    /// A service could not be opened.
    #[error(transparent)]
    Schema(#[from] SchemaError),
    /// A port could not be created or used.
    #[error(transparent)]
    Port(#[from] PortError),
    /// A wake-up event could not be set up.
    #[error(transparent)]
    Wake(#[from] WakeError),
}

/// What the simulator did in a run.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SimSummary {
    /// Images published.
    pub images: u64,
    /// Hand goals received.
    pub goals: u64,
    /// Hand goals refused or abandoned.
    pub goals_failed: u64,
    /// The gripper's verdict (hsr-sim `GraspOutcome` code) if it closed.
    pub grasp_code: Option<u32>,
}

/// A ROS message for the main loop.
enum Inbox {
    Goal(geometry_msgs::PoseStamped),
    Gripper(bool),
    PressRunStop(bool),
}

/// An image the camera thread rendered.
struct Rendered {
    stamp: rosrust::Time,
    mono_ns: u64,
    world_from_camera: Pose<World, CameraOptical>,
    rgb: Grid<[u8; 3]>,
}

/// The simulated robot's settings from the graph file.
struct Setup {
    scene: Scene,
    spec: RobotSpec,
    start: Pose<World, Palm>,
    ros_sim: RosSimSection,
    image_divisor: u32,
}

fn setup(config: &GraphConfig) -> Result<Setup, SimError> {
    let Some(RobotSection::RosSim(ros_sim)) = &config.robot else {
        return Err(SimError::NotRosSim);
    };
    // The same scene, robot model and start as sim-robot's.
    let (scene, spec, start) = sim_robot::setup(config).map_err(SimError::Setup)?;
    Ok(Setup {
        scene,
        spec,
        start,
        ros_sim: ros_sim.clone(),
        image_divisor: config.sim(NAME)?.image_divisor,
    })
}

/// Sends `msg` on `publisher`; a failure is logged (a ROS publish fails only when the node
/// shuts down).
fn send<T: rosrust::Message>(publisher: &rosrust::Publisher<T>, topic: &str, msg: T) {
    if let Err(e) = publisher.send(msg) {
        eprintln!("{NAME}: {topic}: {e}");
    }
}

/// The ROS side.
struct Ros {
    _subscribers: Vec<rosrust::Subscriber>,
    inbox: Receiver<Inbox>,
    image: rosrust::Publisher<sensor_msgs::Image>,
    info: rosrust::Publisher<sensor_msgs::CameraInfo>,
    tf: rosrust::Publisher<tf2_msgs::TFMessage>,
    tf_static: rosrust::Publisher<tf2_msgs::TFMessage>,
    joints: rosrust::Publisher<sensor_msgs::JointState>,
    wrench: rosrust::Publisher<geometry_msgs::WrenchStamped>,
    runstop: rosrust::Publisher<std_msgs::Bool>,
    goal_result: rosrust::Publisher<std_msgs::Bool>,
    gripper_result: rosrust::Publisher<std_msgs::Bool>,
}

impl Ros {
    fn open(config: &GraphConfig) -> Result<Self, SimError> {
        let ros = &config.ros;
        ros_node::join(ROS_NODE)?;
        let (tx, inbox) = crossbeam_channel::bounded(64);
        let subscribers = vec![
            ros_node::subscribe(NAME, &ros.hand_goal_topic, 8, &tx, Inbox::Goal)?,
            ros_node::subscribe(NAME, &ros.gripper_topic, 8, &tx, |m: std_msgs::Bool| {
                Inbox::Gripper(m.data)
            })?,
            ros_node::subscribe(NAME, RUNSTOP_PRESS_TOPIC, 8, &tx, |m: std_msgs::Bool| {
                Inbox::PressRunStop(m.data)
            })?,
        ];
        Ok(Ros {
            _subscribers: subscribers,
            inbox,
            image: ros_node::advertise(&ros.image_topic, false)?,
            info: ros_node::advertise(&ros.camera_info_topic, false)?,
            tf: ros_node::advertise("/tf", false)?,
            tf_static: ros_node::advertise("/tf_static", true)?,
            joints: ros_node::advertise(&ros.joint_states_topic, false)?,
            wrench: ros_node::advertise(&ros.wrench_topic, false)?,
            runstop: ros_node::advertise(&ros.runstop_topic, false)?,
            goal_result: ros_node::advertise(&ros.hand_goal_result_topic, false)?,
            gripper_result: ros_node::advertise(&ros.gripper_result_topic, false)?,
        })
    }
}

/// The ground truth into the graph.
struct Truths {
    robot: ShmPublisher<ipc::Service, SimTruth, ()>,
    camera: ShmPublisher<ipc::Service, SimTruth, ()>,
    robot_sent: Notify,
    camera_sent: Notify,
}

impl Truths {
    fn open(node: &GraphNode) -> Result<Self, SimError> {
        let n = &node.node;
        Ok(Truths {
            robot: services::open_or_create_sim_robot_truth(n)?
                .publisher_builder()
                .create()
                .map_err(|e| PortError::create(&SIM_ROBOT_TRUTH, "publisher", e))?,
            camera: services::open_or_create_sim_camera_truth(n)?
                .publisher_builder()
                .create()
                .map_err(|e| PortError::create(&SIM_CAMERA_TRUTH, "publisher", e))?,
            robot_sent: Notify::new(node, &SIM_ROBOT_TRUTH)?,
            camera_sent: Notify::new(node, &SIM_CAMERA_TRUTH)?,
        })
    }

    fn palm(
        &self,
        kind: TruthKind,
        seq: u64,
        palm: &Pose<World, Palm>,
        code: u32,
    ) -> Result<(), PortError> {
        let t = SimTruth::new(kind, seq, monotonic_ns(), pose_to_wire(palm), code);
        self.robot
            .send_copy(t)
            .map_err(|e| PortError::transfer(&SIM_ROBOT_TRUTH, "send", e))?;
        self.robot_sent.notify();
        Ok(())
    }

    fn image(
        &self,
        seq: u64,
        mono_ns: u64,
        camera: &Pose<World, CameraOptical>,
    ) -> Result<(), PortError> {
        let t = SimTruth::new(
            TruthKind::CameraImage,
            seq,
            mono_ns,
            pose_to_wire(camera),
            0,
        );
        self.camera
            .send_copy(t)
            .map_err(|e| PortError::transfer(&SIM_CAMERA_TRUTH, "send", e))?;
        self.camera_sent.notify();
        Ok(())
    }
}

/// Renders the hand camera at `hz` from the true palm of the instant until `stop` or until the
/// main loop is gone.
fn camera_thread(
    kinematics: Arc<Mutex<Kinematics>>,
    scene: Scene,
    (renderer, rig): (Renderer, Rig),
    hz: f64,
    out: Sender<Rendered>,
) -> Result<(), SimError> {
    let period_ns = (1e9 / hz) as u64;
    std::thread::Builder::new()
        .name("camera".into())
        .spawn(move || {
            let mut next = monotonic_ns();
            while !dlo_ipc::stop::requested() {
                let now = monotonic_ns();
                if now < next {
                    std::thread::sleep(Duration::from_nanos(next - now));
                }
                // Exposure: the pose and both clocks at one instant.
                let mono_ns = monotonic_ns();
                let stamp = rosrust::now();
                let palm = match kinematics.lock() {
                    Ok(k) => k.at(mono_ns).truth,
                    Err(_) => return,
                };
                let world_from_camera = rig.camera(&palm);
                let Some(rgb) = renderer.render_scene(&world_from_camera, &scene).rgb else {
                    return;
                };
                let rendered = Rendered {
                    stamp,
                    mono_ns,
                    world_from_camera,
                    rgb,
                };
                if out.send(rendered).is_err() {
                    return;
                }
                // A camera slower than `hz` streams as fast as it renders.
                next = (next + period_ns).max(monotonic_ns());
            }
        })
        .map(|_| ())
        .map_err(SimError::Thread)
}

/// The palm of a hand goal, if it is one: a finite pose in `map_frame`.
fn goal_pose(
    goal: &geometry_msgs::PoseStamped,
    map_frame: &str,
) -> Result<Pose<World, Palm>, String> {
    if goal.header.frame_id != map_frame {
        return Err(format!(
            "frame `{}` is not `{map_frame}`",
            goal.header.frame_id
        ));
    }
    let (p, q) = (&goal.pose.position, &goal.pose.orientation);
    let t = Vector3::new(p.x, p.y, p.z);
    let q = Quaternion::new(q.w, q.x, q.y, q.z);
    if !(t.iter().all(|v| v.is_finite())
        && q.coords.iter().all(|v| v.is_finite())
        && q.norm() > 0.5)
    {
        return Err("not a finite pose".into());
    }
    Ok(Pose::from_parts(t, UnitQuaternion::new_normalize(q)))
}

/// A goal in progress.
struct Goal {
    seq: u64,
}

/// A gripper motion in progress.
struct GripperMotion {
    close: bool,
    from_rad: f64,
    start_ns: u64,
    end_ns: u64,
}

/// Runs the simulated HSR of `config` on ROS until a stop is requested.
pub fn run(config: &GraphConfig) -> Result<SimSummary, SimError> {
    let Setup {
        scene,
        spec,
        start,
        ros_sim,
        image_divisor,
    } = setup(config)?;
    let topics = config.ros.clone();
    let gripper = Gripper::default();
    let mut robot = SimRobot::new(spec, start, stream_seed(&scene, ROBOT_STREAM));
    let mut noise = ChaCha8Rng::seed_from_u64(stream_seed(&scene, WRENCH_STREAM));
    // The same draws in the same order as sim-robot: the first report, then per move.
    let palms = Palms {
        truth: robot.true_palm(),
        believed: robot.report_palm(),
    };
    let kinematics = Arc::new(Mutex::new(Kinematics::new(palms, ros_sim.speed_m_s)));

    let node = config.graph.node(NAME)?;
    let truths = Truths::open(&node)?;
    let ros = Ros::open(config)?;
    // The camera renders with its true calibration; camera_info and the static TF carry the
    // nominal one, as on the robot.
    let nominal = hand_camera_scaled(image_divisor);
    let truth = true_camera(&scene, &spec);
    let renderer = Renderer::new(&truth.render_camera(&nominal));
    let intrinsics = camera_to_wire(&nominal);
    let (rendered_tx, rendered) = crossbeam_channel::bounded::<Rendered>(2);
    camera_thread(
        kinematics.clone(),
        scene.clone(),
        (renderer, truth.rig()),
        ros_sim.camera_hz,
        rendered_tx,
    )?;
    send(
        &ros.tf_static,
        "/tf_static",
        tf2_msgs::TFMessage {
            transforms: vec![messages::transform(
                &topics.palm_frame,
                &topics.camera_frame,
                rosrust::Time::default(),
                &Rig::default().palm_from_camera,
            )],
        },
    );
    truths.palm(TruthKind::Palm, 0, &palms.truth, 0)?;
    dlo_ipc::graph::announce_ready(NAME);

    let tf_period_ns = (1e9 / ros_sim.tf_hz) as u64;
    let gripper_ns = ros_sim.gripper_ms * 1_000_000;
    let identity = Pose::<World, World>::identity();
    let mut summary = SimSummary::default();
    let mut goal: Option<Goal> = None;
    let mut last_goal_seq = 0u64;
    let mut hand: Option<GripperMotion> = None;
    let mut hand_rad = HAND_OPEN_RAD;
    let mut pressed = false;
    let mut abort_at: Option<u64> = None;
    let (mut next_tf, mut next_slow) = (0u64, 0u64);
    let reply = |publisher: &rosrust::Publisher<std_msgs::Bool>, topic: &str, ok: bool| {
        send(publisher, topic, std_msgs::Bool { data: ok });
    };
    while !dlo_ipc::stop::requested() {
        let now = monotonic_ns();
        let lock = || kinematics.lock().map_err(|_| SimError::CameraStopped);
        // A move that ended: TF shows the target first, then the truth, then the result.
        let arrived = {
            let mut k = lock()?;
            let ended = k.end_ns().is_some_and(|end| now >= end);
            if ended {
                k.arrive();
            }
            ended.then(|| k.at(now))
        };
        if let Some(palms) = arrived {
            if let Some(g) = goal.take() {
                publish_tf(&ros, &topics, &palms, &identity);
                truths.palm(TruthKind::Palm, g.seq, &palms.truth, 0)?;
                reply(&ros.goal_result, &topics.hand_goal_result_topic, true);
            }
        }
        // A run-stop holds the fingers where they are.
        if let (Some(h), false) = (&hand, pressed) {
            let s =
                ((now.saturating_sub(h.start_ns)) as f64 / (h.end_ns - h.start_ns) as f64).min(1.0);
            let to = if h.close {
                HAND_CLOSED_RAD
            } else {
                HAND_OPEN_RAD
            };
            hand_rad = h.from_rad + (to - h.from_rad) * s;
            if now >= h.end_ns {
                if h.close {
                    let truth = lock()?.at(now).truth;
                    let outcome = gripper.close(&truth, &scene);
                    summary.grasp_code = Some(outcome.code());
                    truths.palm(TruthKind::Grasp, last_goal_seq, &truth, outcome.code())?;
                }
                hand = None;
                reply(&ros.gripper_result, &topics.gripper_result_topic, true);
            }
        }
        if abort_at.is_some_and(|t| now >= t) {
            abort_at = None;
            if goal.take().is_some() {
                summary.goals_failed += 1;
                reply(&ros.goal_result, &topics.hand_goal_result_topic, false);
            }
            if hand.take().is_some() {
                reply(&ros.gripper_result, &topics.gripper_result_topic, false);
            }
        }
        if now >= next_tf {
            let palms = lock()?.at(now);
            publish_tf(&ros, &topics, &palms, &identity);
            let depth = messages::press_depth_m(&palms.truth, &gripper, scene.table.height_m);
            let n =
                Vector3::from_fn(|_, _| hsr_sim::perception::gaussian(&mut noise)) * WRENCH_NOISE_N;
            let force = messages::wrist_force(&palms.truth, depth, n);
            send(
                &ros.wrench,
                &topics.wrench_topic,
                messages::wrench(WRENCH_FRAME, rosrust::now(), force),
            );
            send(
                &ros.joints,
                &topics.joint_states_topic,
                messages::joint_state(rosrust::now(), &topics.gripper_joint, hand_rad),
            );
            next_tf = now + tf_period_ns;
        }
        if now >= next_slow {
            reply(&ros.runstop, &topics.runstop_topic, pressed);
            next_slow = now + RUNSTOP_PERIOD_NS;
        }
        let wait =
            Duration::from_nanos(next_tf.saturating_sub(monotonic_ns()).clamp(1, MAX_WAIT_NS));
        crossbeam_channel::select! {
            recv(rendered) -> r => {
                let Ok(r) = r else { return Err(SimError::CameraStopped) };
                summary.images += 1;
                // The truth first: the frame the adapter makes of the image looks it up.
                truths.image(summary.images, r.mono_ns, &r.world_from_camera)?;
                let header = std_msgs::Header {
                    seq: summary.images as u32,
                    ..messages::header(&topics.camera_frame, r.stamp)
                };
                send(&ros.info, &topics.camera_info_topic, messages::camera_info(&intrinsics, header.clone()));
                send(&ros.image, &topics.image_topic, messages::image(&r.rgb, header));
            }
            recv(ros.inbox) -> m => {
                let Ok(m) = m else { break };
                let now = monotonic_ns();
                match m {
                    Inbox::Goal(msg) => {
                        summary.goals += 1;
                        let seq = u64::from(msg.header.seq);
                        if goal.take().is_some() {
                            summary.goals_failed += 1;
                            eprintln!("{NAME}: goal abandoned for goal {seq}");
                            reply(&ros.goal_result, &topics.hand_goal_result_topic, false);
                        }
                        let target = goal_pose(&msg, &topics.map_frame);
                        let moved = match (&target, pressed) {
                            (_, true) => Err("the run-stop is pressed".to_string()),
                            (Err(e), _) => Err(e.clone()),
                            (Ok(t), false) => robot.move_to(t).map_err(|e| e.to_string()),
                        };
                        match moved {
                            Ok(()) => {
                                let to = Palms { truth: robot.true_palm(), believed: robot.report_palm() };
                                lock()?.start(to, now);
                                last_goal_seq = seq;
                                goal = Some(Goal { seq });
                            }
                            Err(reason) => {
                                summary.goals_failed += 1;
                                eprintln!("{NAME}: goal {seq} refused: {reason}");
                                reply(&ros.goal_result, &topics.hand_goal_result_topic, false);
                            }
                        }
                    }
                    Inbox::Gripper(close) => {
                        if pressed {
                            eprintln!("{NAME}: gripper command refused: the run-stop is pressed");
                            reply(&ros.gripper_result, &topics.gripper_result_topic, false);
                        } else {
                            hand = Some(GripperMotion { close, from_rad: hand_rad, start_ns: now, end_ns: now + gripper_ns });
                        }
                    }
                    Inbox::PressRunStop(true) if !pressed => {
                        // As on the HSR: the button cuts the motors at once and says so; the
                        // controller reports the goal it was carrying out aborted later.
                        pressed = true;
                        reply(&ros.runstop, &topics.runstop_topic, true);
                        eprintln!("{NAME}: run-stop pressed: motion halted");
                        lock()?.halt(now);
                        if goal.is_some() || hand.is_some() {
                            abort_at = Some(now + ABORT_DELAY_NS);
                        }
                    }
                    Inbox::PressRunStop(_) => {}
                }
            }
            default(wait) => {}
        }
    }
    Ok(summary)
}

/// Publishes the believed palm on `/tf`: `map → odom → base_footprint` (the identity: the
/// simulator has no base) and `base_footprint → palm`.
fn publish_tf(
    ros: &Ros,
    topics: &dlo_graph::config::RosSection,
    palms: &Palms,
    identity: &Pose<World, World>,
) {
    let stamp = rosrust::now();
    let transforms = vec![
        messages::transform(&topics.map_frame, "odom", stamp, identity),
        messages::transform("odom", "base_footprint", stamp, identity),
        messages::transform("base_footprint", &topics.palm_frame, stamp, &palms.believed),
    ];
    send(&ros.tf, "/tf", tf2_msgs::TFMessage { transforms });
}
