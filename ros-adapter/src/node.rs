//! The ros-adapter process: the [`Machine`] wired to rosrust (subscribers, publishers) and to
//! the graph's iceoryx2 services.
//!
//! rosrust calls each subscription's callback on a thread of its own; the callbacks only move
//! the message into one bounded channel, and the main loop (this thread) drains it, advances
//! the machine, carries out its actions, and waits on the motion-command wake-up event between
//! passes (at most [`TICK`]). Every 500 ms, and after every action it carried out, it
//! publishes the status. After each frame sent into the graph it republishes the camera poses
//! of every view so far (latched, for RViz).
//!
//! It records the latency it adds per cycle ([`Latencies`]): from an image's callback to its
//! frame in shared memory (the wait for TF at the image's stamp and the 5 ms poll included),
//! and from a motion command's receipt from shared memory to its hand goal's `send()` on ROS
//! (the wait for the bridge's subscription included). [`Summary`] carries both; the exit line
//! prints their p50 and max.

use std::time::Duration;

use crossbeam_channel::{Receiver, Sender};
use dlo_graph::config::{CameraSection, RobotSection};
use dlo_graph::GraphConfig;
use dlo_ipc::wake::TICK;
use dlo_ipc::{monotonic_ns, GraphError, GraphNode, Notify, PortError, WakeError, WakeOn};
use iceoryx2::port::publisher::Publisher as ShmPublisher;
use iceoryx2::port::subscriber::Subscriber as ShmSubscriber;
use iceoryx2::service::ipc;
use shm_schema::services::{self, CAMERA_FRAMES, MOTION_COMMANDS, ROBOT_STATE, SPLINE_STATES};
use shm_schema::{FrameHeader, MotionCommand, Pose7, RobotState, SchemaError, SplineState};

use crate::convert::{self, stamp_ns};
use crate::latency::Latencies;
use crate::machine::{Action, Image, Machine, Settings, StepDescent};
use crate::msg::{
    diagnostic_msgs, geometry_msgs, sensor_msgs, std_msgs, tf2_msgs, visualization_msgs,
};
use crate::ros_node::{self, RosError};
use crate::safety::GoalLimits;

/// The node's name in the graph.
pub const NAME: &str = "ros-adapter";

/// How many ROS messages may wait for the main loop.
const INBOX: usize = 256;

/// How often the status is published.
const STATUS_PERIOD_NS: u64 = 500_000_000;

/// Views (and goals) the run keeps room for before it allocates again.
const EXPECTED_VIEWS: usize = 64;

/// The adapter could not run.
#[derive(Debug, thiserror::Error)]
pub enum AdapterError {
    /// The adapter is the camera and the robot together: a graph with only one of them from
    /// ROS has no use for it.
    #[error("the ros-adapter serves camera and robot together: set [camera] source = \"ros\" and [robot] source = \"ros\" (or no [robot])")]
    Roles,
    /// Joining the master, advertising or subscribing failed.
    #[error(transparent)]
    Ros(#[from] RosError),
    /// A topic could not be advertised or subscribed.
    #[error("{topic}: cannot {action}: {detail}")]
    Topic {
        /// The topic.
        topic: String,
        /// `advertise` or `subscribe`.
        action: &'static str,
        /// rosrust's reason.
        detail: String,
    },
    /// `[method] config` (whose `[grasp.descent]` the adapter carries out) could not be read.
    #[error(transparent)]
    Method(#[from] dlo_graph::MethodError),
    /// The node could not be created.
    #[error(transparent)]
    Node(#[from] GraphError),
    /// A service could not be opened.
    #[error(transparent)]
    Schema(#[from] SchemaError),
    /// A port could not be created or used.
    #[error(transparent)]
    Port(#[from] PortError),
    /// A wake-up event could not be set up or waited on.
    #[error(transparent)]
    Wake(#[from] WakeError),
}

/// What the adapter did in a run.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Summary {
    /// Frames published into the graph.
    pub frames: u64,
    /// Hand goals sent.
    pub goals: u64,
    /// Why it entered the safe state, if it did.
    pub safe_state: Option<String>,
    /// Per frame: from the image's receipt (its callback) to the frame sent into the graph.
    pub frame_latency: Latencies,
    /// Per hand goal: from the motion command's receipt from the graph to the goal sent on ROS.
    pub goal_latency: Latencies,
}

impl std::fmt::Display for Summary {
    /// The exit line: counts, the latencies added, and the safe state's reason.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} frames, {} goals; image to frame: {}; command to goal: {}",
            self.frames, self.goals, self.frame_latency, self.goal_latency
        )?;
        if let Some(reason) = &self.safe_state {
            write!(f, "; safe state: {reason}")?;
        }
        Ok(())
    }
}

/// A ROS message for the main loop.
enum Inbox {
    Image(Box<Image>),
    Info(Box<sensor_msgs::CameraInfo>),
    Tf(tf2_msgs::TFMessage, bool),
    Joints(Box<sensor_msgs::JointState>, u64),
    Wrench(Box<geometry_msgs::WrenchStamped>, u64),
    RunStop(bool),
    GoalResult(bool),
    GripperResult(bool),
    MasterLost(String),
    /// The nodes that publish the hand goals' and the gripper commands' result topics.
    Servers(Vec<String>, Vec<String>),
}

/// How often the master is asked whether it is there.
const MASTER_PERIOD: Duration = Duration::from_secs(1);

/// Asks the master for its system state at once and then every [`MASTER_PERIOD`] on a thread
/// of its own (the call may block on a lost network): the nodes that publish `result_topics`
/// (the hand goals', the gripper's) go to the main loop each time ([`Servers`]); the first
/// failure goes to it once, as the master lost.
fn watch_master(tx: Sender<Inbox>, result_topics: [String; 2]) -> Result<(), AdapterError> {
    std::thread::Builder::new()
        .name("master-watch".into())
        .spawn(move || loop {
            match rosrust::state() {
                Ok(state) => {
                    let publishers = |topic: &str| {
                        state
                            .publishers
                            .iter()
                            .find(|t| t.name == topic)
                            .map(|t| t.connections.clone())
                            .unwrap_or_default()
                    };
                    let servers = Inbox::Servers(
                        publishers(&result_topics[0]),
                        publishers(&result_topics[1]),
                    );
                    if tx.send(servers).is_err() {
                        return;
                    }
                }
                Err(e) => {
                    let _ = tx.send(Inbox::MasterLost(e.to_string()));
                    return;
                }
            }
            std::thread::sleep(MASTER_PERIOD);
        })
        .map(|_| ())
        .map_err(|e| AdapterError::Topic {
            topic: "(master)".into(),
            action: "watch",
            detail: e.to_string(),
        })
}

/// The machine's settings from the graph file (and the guarded descent from its method's
/// configuration).
pub fn settings(config: &GraphConfig) -> Result<Settings, AdapterError> {
    let ros = &config.ros;
    let descent = config
        .method_config()?
        .grasp
        .descent
        .map(|plan| StepDescent {
            plan,
            step_m: ros.descent_step_m,
            samples: ros.descent_samples,
        });
    Ok(Settings {
        limits: GoalLimits {
            workspace_min: config.rt_loop.workspace_min,
            workspace_max: config.rt_loop.workspace_max,
            max_step_m: ros.max_step_m,
        },
        map_frame: ros.map_frame.clone(),
        palm_frame: ros.palm_frame.clone(),
        camera_frame: ros.camera_frame.clone(),
        image_topic: ros.image_topic.clone(),
        camera_info_topic: ros.camera_info_topic.clone(),
        max_tf_age_ns: ros.max_tf_age_ms as i64 * 1_000_000,
        tf_wait_ns: ros.tf_wait_ms * 1_000_000,
        camera_timeout_ns: ros.camera_timeout_ms * 1_000_000,
        joint_states_topic: ros.joint_states_topic.clone(),
        wrench_topic: ros.wrench_topic.clone(),
        gripper_joint: ros.gripper_joint.clone(),
        joint_states_timeout_ns: ros.joint_states_timeout_ms * 1_000_000,
        wrench_timeout_ns: ros.wrench_timeout_ms * 1_000_000,
        max_contact_force_n: ros.max_contact_force_n,
        descent,
    })
}

/// The ROS side: subscriptions (kept alive) and publishers.
struct Ros {
    _subscribers: Vec<rosrust::Subscriber>,
    inbox: Receiver<Inbox>,
    goals: rosrust::Publisher<geometry_msgs::PoseStamped>,
    gripper: rosrust::Publisher<std_msgs::Bool>,
    /// The nodes that carry out the hand goals and the gripper commands.
    goal_servers: Servers,
    gripper_servers: Servers,
    markers: rosrust::Publisher<visualization_msgs::MarkerArray>,
    grasp: rosrust::Publisher<geometry_msgs::PoseStamped>,
    view_poses: rosrust::Publisher<geometry_msgs::PoseArray>,
    status: rosrust::Publisher<diagnostic_msgs::DiagnosticArray>,
}

impl Ros {
    fn open(config: &GraphConfig) -> Result<Self, AdapterError> {
        let ros = &config.ros;
        ros_node::join(&ros.node_name)?;
        let (tx, inbox) = crossbeam_channel::bounded(INBOX);
        let subscribers = vec![
            ros_node::subscribe(NAME, &ros.image_topic, 2, &tx, |msg: sensor_msgs::Image| {
                Inbox::Image(Box::new(Image {
                    msg,
                    received_mono_ns: monotonic_ns(),
                    received_ros_ns: stamp_ns(&rosrust::now()),
                }))
            })?,
            ros_node::subscribe(NAME, &ros.camera_info_topic, 2, &tx, |m| {
                Inbox::Info(Box::new(m))
            })?,
            ros_node::subscribe(NAME, "/tf", 100, &tx, |m| Inbox::Tf(m, false))?,
            ros_node::subscribe(NAME, "/tf_static", 100, &tx, |m| Inbox::Tf(m, true))?,
            ros_node::subscribe(NAME, &ros.joint_states_topic, 10, &tx, |m| {
                Inbox::Joints(Box::new(m), monotonic_ns())
            })?,
            ros_node::subscribe(NAME, &ros.wrench_topic, 10, &tx, |m| {
                Inbox::Wrench(Box::new(m), monotonic_ns())
            })?,
            ros_node::subscribe(NAME, &ros.runstop_topic, 4, &tx, |m: std_msgs::Bool| {
                Inbox::RunStop(m.data)
            })?,
            ros_node::subscribe(
                NAME,
                &ros.hand_goal_result_topic,
                4,
                &tx,
                |m: std_msgs::Bool| Inbox::GoalResult(m.data),
            )?,
            ros_node::subscribe(
                NAME,
                &ros.gripper_result_topic,
                4,
                &tx,
                |m: std_msgs::Bool| Inbox::GripperResult(m.data),
            )?,
        ];
        watch_master(
            tx.clone(),
            [
                ros.hand_goal_result_topic.clone(),
                ros.gripper_result_topic.clone(),
            ],
        )?;
        let markers = ros_node::advertise(&ros.markers_topic, true)?;
        let grasp = ros_node::advertise(&ros.grasp_pose_topic, true)?;
        let view_poses = ros_node::advertise(&ros.view_poses_topic, true)?;
        let status = ros_node::advertise(&ros.status_topic, true)?;
        Ok(Ros {
            _subscribers: subscribers,
            inbox,
            goals: ros_node::advertise(&ros.hand_goal_topic, false)?,
            gripper: ros_node::advertise(&ros.gripper_topic, false)?,
            goal_servers: Servers::default(),
            gripper_servers: Servers::default(),
            markers,
            grasp,
            view_poses,
            status,
        })
    }
}

/// The graph side: the ports, built once.
struct Shm {
    frames: ShmPublisher<ipc::Service, [u8], FrameHeader>,
    states: ShmPublisher<ipc::Service, RobotState, ()>,
    commands: ShmSubscriber<ipc::Service, MotionCommand, ()>,
    splines: ShmSubscriber<ipc::Service, SplineState, ()>,
    on_commands: WakeOn,
    frames_sent: Notify,
    states_sent: Notify,
}

impl Shm {
    fn open(node: &GraphNode) -> Result<Self, AdapterError> {
        let n = &node.node;
        Ok(Shm {
            frames: services::open_or_create_camera_frames(n)?
                .publisher_builder()
                .initial_max_slice_len(CAMERA_FRAMES.max_slice_len)
                .create()
                .map_err(|e| PortError::create(&CAMERA_FRAMES, "publisher", e))?,
            states: services::open_or_create_robot_state(n)?
                .publisher_builder()
                .create()
                .map_err(|e| PortError::create(&ROBOT_STATE, "publisher", e))?,
            commands: services::open_or_create_motion_commands(n)?
                .subscriber_builder()
                .create()
                .map_err(|e| PortError::create(&MOTION_COMMANDS, "subscriber", e))?,
            splines: services::open_or_create_spline_states(n)?
                .subscriber_builder()
                .create()
                .map_err(|e| PortError::create(&SPLINE_STATES, "subscriber", e))?,
            on_commands: WakeOn::new(node, &MOTION_COMMANDS)?,
            frames_sent: Notify::new(node, &CAMERA_FRAMES)?,
            states_sent: Notify::new(node, &ROBOT_STATE)?,
        })
    }

    fn send_state(&self, state: RobotState) -> Result<(), PortError> {
        self.states
            .send_copy(state)
            .map_err(|e| PortError::transfer(&ROBOT_STATE, "send", e))?;
        self.states_sent.notify();
        Ok(())
    }

    /// The frame: `header` and the image's pixels as RGB8, written straight into the loan (one
    /// copy for a packed `rgb8` image, converted row by row otherwise). Its readers are told
    /// before the copy ([`Notify::announce`]), so that they are awake and polling when it is
    /// published.
    fn send_frame(
        &self,
        header: FrameHeader,
        image: &Image,
        topic: &str,
    ) -> Result<(), AdapterError> {
        // The machine only keeps images that pass this check.
        let view = convert::rgb8_view(&image.msg, topic).map_err(|e| AdapterError::Topic {
            topic: topic.into(),
            action: "read",
            detail: e.to_string(),
        })?;
        let mut loan = self
            .frames
            .loan_slice_uninit(view.len())
            .map_err(|e| PortError::transfer(&CAMERA_FRAMES, "loan", e))?;
        *loan.user_header_mut() = header;
        self.frames_sent.announce();
        let loan = match view.packed() {
            Some(bytes) => loan.write_from_slice(bytes),
            None => {
                let mut bytes = view.bytes();
                loan.write_from_fn(|_| bytes.next().unwrap_or(0))
            }
        };
        loan.send()
            .map_err(|e| PortError::transfer(&CAMERA_FRAMES, "send", e))?;
        self.frames_sent.notify();
        Ok(())
    }
}

/// A command for the robot side waiting for its subscriber.
enum Pending {
    /// A hand goal, and when its motion command was received from the graph (monotonic ns).
    Goal(u64, geometry_msgs::PoseStamped, u64),
    Gripper(u64, std_msgs::Bool),
}

/// The nodes that carry out one command topic's messages: those that publish its result topic,
/// as the master lists them (read by [`watch_master`]'s thread, so that no goal waits on a call
/// to the master). A command goes out once all of them are connected to the command topic. A
/// count of its subscribers would count any listener as well (`rostopic echo`, `rosbag record`):
/// a goal sent then reaches the listener and misses the node that moves the arm, whose
/// connection came later (CI's run-stop test through ROS lost its first goal so, under load, to
/// the test's own observer). No answering node, or one that never connects, keeps the command
/// back until its deadline: the safe state, no motion.
#[derive(Default)]
struct Servers {
    /// The answering nodes as last read from the master.
    known: Vec<String>,
}

impl Servers {
    /// Whether every answering node is connected to `publisher`, and there is one.
    fn connected<T: rosrust::Message>(&self, publisher: &rosrust::Publisher<T>) -> bool {
        if self.known.is_empty() {
            return false;
        }
        let subscribed = publisher.subscriber_names();
        self.known.iter().all(|node| subscribed.contains(node))
    }
}

/// Sends `pending` once the nodes that carry it out are connected to its topic (a hand goal's
/// latency into `goal_latency`); else gives it back.
fn send_pending(
    ros: &Ros,
    topics: &dlo_graph::config::RosSection,
    pending: Pending,
    goal_latency: &mut Latencies,
) -> Option<Pending> {
    let (result, topic, seq) = match pending {
        Pending::Goal(seq, goal, received_ns) => {
            if !ros.goal_servers.connected(&ros.goals) {
                return Some(Pending::Goal(seq, goal, received_ns));
            }
            let result = ros.goals.send(goal);
            goal_latency.record(monotonic_ns().saturating_sub(received_ns));
            (result, &topics.hand_goal_topic, seq)
        }
        Pending::Gripper(seq, command) => {
            if !ros.gripper_servers.connected(&ros.gripper) {
                return Some(Pending::Gripper(seq, command));
            }
            (ros.gripper.send(command), &topics.gripper_topic, seq)
        }
    };
    if let Err(e) = result {
        eprintln!("{NAME}: {topic}: command {seq}: {e}");
    }
    None
}

/// Publishes the machine's status on ROS.
fn publish_status(ros: &Ros, machine: &Machine) {
    let (safe, message, values) = machine.status();
    let msg = convert::status(rosrust::now(), safe, &message, &values);
    if let Err(e) = ros.status.send(msg) {
        eprintln!("{NAME}: status: {e}");
    }
}

/// Runs the adapter until a stop is requested (SIGINT/SIGTERM).
pub fn run(config: &GraphConfig) -> Result<Summary, AdapterError> {
    let camera_is_ros = matches!(config.camera, CameraSection::Ros);
    let robot_is_ros = matches!(
        config.robot,
        Some(RobotSection::Ros | RobotSection::RosSim(_)) | None
    );
    if !(camera_is_ros && robot_is_ros) {
        return Err(AdapterError::Roles);
    }
    let settings = settings(config)?;
    let node = config.graph.node(NAME)?;
    let shm = Shm::open(&node)?;
    let mut ros = Ros::open(config)?;
    let topics = &config.ros;
    let mut machine = Machine::new(settings, monotonic_ns(), stamp_ns(&rosrust::now()));
    dlo_ipc::graph::announce_ready(NAME);

    let mut actions = Vec::new();
    let mut pending: Option<Pending> = None;
    let mut next_status_ns = 0u64;
    let mut views: Vec<Pose7> = Vec::with_capacity(EXPECTED_VIEWS);
    let mut frame_latency = Latencies::with_capacity(EXPECTED_VIEWS);
    let mut goal_latency = Latencies::with_capacity(EXPECTED_VIEWS);
    let mut command_received_ns = 0u64;
    while !dlo_ipc::stop::requested() {
        while let Ok(message) = ros.inbox.try_recv() {
            let now_ros = stamp_ns(&rosrust::now());
            match message {
                Inbox::Image(image) => {
                    if let Err(e) = machine.on_image(*image) {
                        eprintln!("{NAME}: {e}");
                    }
                }
                Inbox::Info(info) => {
                    if let Err(e) = machine.on_camera_info(&info) {
                        eprintln!("{NAME}: {e}");
                    }
                }
                Inbox::Tf(tf, is_static) => {
                    for e in machine.on_tf(&tf, is_static) {
                        let topic = if is_static { "/tf_static" } else { "/tf" };
                        eprintln!("{NAME}: {topic}: {e}");
                    }
                }
                Inbox::Joints(joints, received_ns) => {
                    if let Err(e) = machine.on_joint_states(&joints, received_ns) {
                        eprintln!("{NAME}: {e}");
                    }
                }
                Inbox::Wrench(wrench, received_ns) => {
                    if let Err(e) = machine.on_wrench(&wrench, received_ns, &mut actions) {
                        eprintln!("{NAME}: {e}");
                    }
                }
                Inbox::RunStop(pressed) => {
                    machine.on_runstop(pressed, &topics.runstop_topic, &mut actions)
                }
                Inbox::GoalResult(ok) => machine.on_goal_result(ok, now_ros, &mut actions),
                Inbox::GripperResult(ok) => machine.on_gripper_result(ok, now_ros, &mut actions),
                Inbox::MasterLost(reason) => machine.on_master_lost(&reason, &mut actions),
                Inbox::Servers(goal, gripper) => {
                    ros.goal_servers.known = goal;
                    ros.gripper_servers.known = gripper;
                }
            }
        }
        while machine.accepts_commands() {
            let Some(sample) = shm
                .commands
                .receive()
                .map_err(|e| PortError::transfer(&MOTION_COMMANDS, "receive", e))?
            else {
                break;
            };
            let command = *sample.payload();
            drop(sample);
            command_received_ns = monotonic_ns();
            machine.on_command(&command, command_received_ns, &mut actions);
            if !actions.is_empty() {
                break;
            }
        }
        machine.tick(monotonic_ns(), &mut actions);
        let mut changed = false;
        for action in actions.drain(..) {
            changed = true;
            match action {
                Action::State(state) => shm.send_state(state)?,
                Action::Frame(header) => {
                    if let Some(image) = machine.image() {
                        shm.send_frame(header, image, &topics.image_topic)?;
                        frame_latency.record(monotonic_ns().saturating_sub(image.received_mono_ns));
                        views.push(header.world_from_camera);
                        let poses =
                            convert::view_poses(&views, &topics.map_frame, image.msg.header.stamp);
                        if let Err(e) = ros.view_poses.send(poses) {
                            eprintln!("{NAME}: {}: {e}", topics.view_poses_topic);
                        }
                    }
                }
                Action::Goal {
                    seq,
                    world_from_palm,
                } => {
                    // The header's seq is the rt-loop's command sequence (rosrust keeps a
                    // non-zero seq), so the robot side can name the command it carries out.
                    let goal = geometry_msgs::PoseStamped {
                        header: std_msgs::Header {
                            seq: seq as u32,
                            ..convert::header(&topics.map_frame, rosrust::now())
                        },
                        pose: convert::ros_pose(&world_from_palm),
                    };
                    pending = Some(Pending::Goal(seq, goal, command_received_ns));
                }
                Action::Gripper { seq, close } => {
                    pending = Some(Pending::Gripper(seq, std_msgs::Bool { data: close }));
                }
                Action::SafeState { fault, reason } => {
                    eprintln!("{NAME}: safe state ({fault}): {reason}");
                }
            }
        }
        // A command leaves only once the robot side listens (rosrust drops a message nobody is
        // connected to yet), and never once the safe state is entered; the command's deadline
        // bounds the wait.
        if machine.safe_state().is_some() {
            pending = None;
        }
        pending = pending.and_then(|p| send_pending(&ros, topics, p, &mut goal_latency));
        let mut latest = None;
        while let Some(sample) = shm
            .splines
            .receive()
            .map_err(|e| PortError::transfer(&SPLINE_STATES, "receive", e))?
        {
            latest = Some(*sample.payload());
        }
        if let Some(state) = latest {
            let now = rosrust::now();
            if let Some(markers) = convert::spline_markers(&state, &topics.map_frame, now) {
                if let Err(e) = ros.markers.send(markers) {
                    eprintln!("{NAME}: {}: {e}", topics.markers_topic);
                }
            }
            if let Some(grasp) = convert::grasp_pose(&state, &topics.map_frame, now) {
                if let Err(e) = ros.grasp.send(grasp) {
                    eprintln!("{NAME}: {}: {e}", topics.grasp_pose_topic);
                }
            }
        }
        let now = monotonic_ns();
        if changed || now >= next_status_ns {
            publish_status(&ros, &machine);
            next_status_ns = now + STATUS_PERIOD_NS;
        }
        shm.on_commands.wait(Duration::from_millis(5).min(TICK))?;
    }
    let (frames, goals, _) = machine.counts();
    rosrust::shutdown();
    Ok(Summary {
        frames,
        goals,
        safe_state: machine.safe_state().map(|(_, r)| r.clone()),
        frame_latency,
        goal_latency,
    })
}
