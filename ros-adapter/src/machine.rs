//! What the adapter does, as a state machine without I/O: ROS messages, motion commands and
//! the passing of time go in, [`Action`]s (a robot state, a camera frame, a hand goal, a
//! gripper command) come out. [`crate::node`] wires it to rosrust and iceoryx2; the tests
//! drive it with known inputs and times.
//!
//! The protocol is the look-and-move one of the graph (as `sim-robot` and `camera-capture`
//! speak it together):
//!
//! 1. **Settle.** At the start, and after each hand goal the robot reports reached, the adapter
//!    waits for the first camera image stamped after that moment (the camera at rest), looks
//!    up `map → palm` and `map → camera` in TF at the image's stamp, and publishes the robot
//!    state (`last_done_seq` = the command) and then the frame (pose of the capture instant,
//!    camera_info's intrinsics). After a grasp it publishes the state with the gripper closed
//!    and no frame.
//! 2. **Idle.** The next motion command is checked ([`crate::safety`]): a `Move` goes out as a
//!    hand goal, a `Grasp` as a hand goal followed by a gripper close, a `Stop` sends nothing
//!    and is answered with the last state.
//! 3. **Moving / closing.** The adapter waits for the robot side's result (`std_msgs/Bool`) up
//!    to the command's deadline.
//!
//! **The contact-guarded grasp** (when the method's configuration has `[grasp.descent]`,
//! [`Settings::descent`]): a `Grasp` goes first to `start_above_m` above the planned pose; at
//! rest there the wrist force averaged over `samples` wrenches is the tare. Then hand goals of
//! `step_m` straight down, the force averaged at rest after each (only wrenches stamped at or
//! after the goal's result was taken: an earlier one may have been measured in motion and come
//! late over its own connection): a rise over the tare beyond
//! `contact_force_n` is the surface. One more goal puts the fingertips `press_m` into it (the
//! rise over `contact_stiffness_n_per_m` is how far they are in), then the gripper closes. No
//! contact down to `max_below_m` below the plan: the safe state, [`RobotFault::NoContact`], the
//! gripper open. All of it within the command's deadline, every goal inside the workspace box.
//!
//! **The robot's driver** must be alive before and while the robot is driven: the joint states
//! and the wrist wrench are watched like the camera, each silent for its timeout
//! (`joint_states_timeout`, `wrench_timeout`, counted from the start as well) is a fault. The
//! first state and view wait for the first joint state and the first wrench, so a robot whose
//! driver never spoke is never sent a goal; the timeouts bound that wait as `camera_timeout`
//! bounds the wait for the first image. The joint states also give the gripper's opening
//! (`gripper_joint`, reported in the status).
//!
//! **Contact sensing.** The wrist sensor's raw force carries an offset and the hand's weight,
//! so the force is measured against a bias: the latest wrench before each hand goal or gripper
//! command is sent (the robot at rest). While the goal or the gripper command is out, a
//! wrench whose force differs from the bias by more than `max_contact_force_n` (the magnitude
//! of the difference) is a contact, and a fault.
//!
//! **The safe state** is entered, with its reason, on a refused command, a run-stop press, a
//! lost ROS master, a camera silent for `camera_timeout`, TF that does not reach an image's stamp within
//! `tf_wait` (or only through samples older than `max_tf_age`), a failed goal or one not
//! reported by its deadline, silent joint states or wrench, or a contact force beyond the
//! limit. It is latched for the run: the robot state carries the [`RobotFault`], every later
//! command is answered with it, and no goal or gripper command is ever sent again.

use shm_schema::{
    CameraIntrinsics, FrameHeader, ImageEncoding, MotionCommand, Pose7, RobotFault, RobotState,
};

use crate::convert::{self, BadMessage};
use crate::msg::{geometry_msgs, sensor_msgs, tf2_msgs};
use crate::safety::{Checked, GoalLimits};
use crate::tf::{TfBuffer, TfError, TfInsertError};
use dlo_core::config::DescentConfig;
use dlo_core::pose::{CameraOptical, Palm, Pose, World};

/// How much TF history the adapter keeps.
const TF_CACHE_NS: i64 = 10_000_000_000;

/// The machine's settings, from the graph file.
#[derive(Debug, Clone, PartialEq)]
pub struct Settings {
    /// The goal limits.
    pub limits: GoalLimits,
    /// The world frame.
    pub map_frame: String,
    /// The palm frame.
    pub palm_frame: String,
    /// The camera's optical frame.
    pub camera_frame: String,
    /// The image topic (for messages).
    pub image_topic: String,
    /// The camera_info topic (for messages).
    pub camera_info_topic: String,
    /// The oldest TF sample an interpolation may use (ns from the stamp).
    pub max_tf_age_ns: i64,
    /// How long TF may take to reach an image's stamp (ns).
    pub tf_wait_ns: u64,
    /// Silence after which the camera is lost (ns).
    pub camera_timeout_ns: u64,
    /// The joint states topic (for messages).
    pub joint_states_topic: String,
    /// The wrist wrench topic (for messages).
    pub wrench_topic: String,
    /// The joint whose position is the gripper's opening.
    pub gripper_joint: String,
    /// Silence after which the robot's driver is lost (ns).
    pub joint_states_timeout_ns: u64,
    /// Silence after which the wrist sensor is lost (ns).
    pub wrench_timeout_ns: u64,
    /// The largest contact force while a command is out (N, against the bias).
    pub max_contact_force_n: f64,
    /// The contact-guarded grasp, when the method has one.
    pub descent: Option<StepDescent>,
}

/// The contact-guarded grasp on ROS: the method's `[grasp.descent]` carried out in hand goals
/// of `step_m` (`[ros] descent_step_m`), the wrist force averaged over `samples` wrenches at
/// rest after each (`[ros] descent_samples`). See the module docs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepDescent {
    /// The method's plan.
    pub plan: DescentConfig,
    /// One step down (m).
    pub step_m: f64,
    /// Wrenches averaged at rest.
    pub samples: u32,
}

/// A guarded grasp in progress.
#[derive(Debug, Clone, Copy, PartialEq)]
struct DescentRun {
    /// Where the descent starts (the planned pose `start_above_m` higher).
    start: Pose<World, Palm>,
    /// Steps taken below it.
    steps: u32,
    /// The force at rest at the start (N, the sensor's frame).
    tare: Option<[f64; 3]>,
    /// While the arm is at rest and the wrenches are being averaged (else a step is out): when
    /// the robot side reported it at rest (ROS ns). Only wrenches stamped at or after that are
    /// averaged: one stamped before may have been measured while the arm still moved, and reach
    /// the adapter after the result (topics are separate connections).
    at_rest_since_ros_ns: Option<i64>,
    /// The sum of the wrenches read so far, and how many.
    sum: [f64; 3],
    read: u32,
}

/// A message stream that must keep coming: when its last usable message arrived (or the
/// start), whether one ever did, and the last one refused.
#[derive(Debug, Clone)]
struct Liveness {
    last_mono_ns: u64,
    seen: bool,
    last_bad: Option<String>,
}

impl Liveness {
    fn new(start_mono_ns: u64) -> Self {
        Liveness {
            last_mono_ns: start_mono_ns,
            seen: false,
            last_bad: None,
        }
    }

    fn alive(&mut self, mono_ns: u64) {
        self.last_mono_ns = mono_ns;
        self.seen = true;
    }

    /// Why the stream (`what` on `topic`) counts as silent at `now_mono_ns`, if it does.
    fn silent(&self, what: &str, topic: &str, now_mono_ns: u64, timeout_ns: u64) -> Option<String> {
        let silent_ns = now_mono_ns.saturating_sub(self.last_mono_ns);
        if silent_ns <= timeout_ns {
            return None;
        }
        let mut reason = format!(
            "{what} silent: no usable message on {topic} for {} ms",
            silent_ns / 1_000_000
        );
        if !self.seen {
            reason.push_str(" (none since the start)");
        }
        if let Some(bad) = &self.last_bad {
            reason.push_str(&format!(" (last refused: {bad})"));
        }
        Some(reason)
    }
}

/// A camera image as received.
#[derive(Debug, Clone)]
pub struct Image {
    /// The message.
    pub msg: sensor_msgs::Image,
    /// Monotonic time of receipt (ns).
    pub received_mono_ns: u64,
    /// ROS time of receipt (ns).
    pub received_ros_ns: i64,
}

impl Image {
    /// The image's stamp (ROS time, ns).
    pub fn stamp_ns(&self) -> i64 {
        convert::stamp_ns(&self.msg.header.stamp)
    }

    /// The capture instant on the monotonic clock: the receipt less the transport delay seen
    /// in ROS time.
    pub fn capture_mono_ns(&self) -> u64 {
        let delay = self.received_ros_ns.saturating_sub(self.stamp_ns()).max(0) as u64;
        self.received_mono_ns.saturating_sub(delay)
    }
}

/// What the machine asks its driver to do.
#[derive(Debug, Clone, PartialEq)]
pub enum Action {
    /// Publish this robot state into the graph.
    State(RobotState),
    /// Publish the latest image ([`Machine::image`]) into the graph with this header.
    Frame(FrameHeader),
    /// Publish a hand goal: the palm pose in the map frame.
    Goal {
        /// The motion command it carries out.
        seq: u64,
        /// The palm target.
        world_from_palm: Pose7,
    },
    /// Publish a gripper command (`true`: close).
    Gripper {
        /// The motion command it carries out.
        seq: u64,
        /// Close (`true`) or open.
        close: bool,
    },
    /// The safe state was entered for this reason (log it, publish the status).
    SafeState {
        /// The fault the robot state carries.
        fault: RobotFault,
        /// Why, in words.
        reason: String,
    },
}

/// Where the machine is in the protocol.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    /// Waiting for an image stamped at or after `after_ros_ns` to report command `seq` done
    /// (with a frame if `view`).
    Settle {
        /// The command being reported.
        seq: u64,
        /// The earliest image stamp that shows the robot at rest (ROS ns).
        after_ros_ns: i64,
        /// Whether a frame is due.
        view: bool,
        /// When the first image stamped after `after_ros_ns` arrived (monotonic ns): TF and
        /// camera_info have `tf_wait` from then.
        first_image_mono_ns: Option<u64>,
    },
    /// Waiting for a motion command.
    Idle,
    /// A hand goal is out.
    Moving {
        /// The command.
        seq: u64,
        /// Close the gripper after it.
        grasp: bool,
        /// The command's deadline (monotonic ns; 0: none).
        deadline_ns: u64,
    },
    /// A contact-guarded grasp descends: a step goal is out, or the force at rest is read.
    Descending {
        /// The command.
        seq: u64,
        /// The command's deadline (monotonic ns; 0: none).
        deadline_ns: u64,
    },
    /// The descent felt the surface: the goal to the closing height is out.
    Lifting {
        /// The command.
        seq: u64,
        /// The command's deadline (monotonic ns; 0: none).
        deadline_ns: u64,
    },
    /// The gripper close is out.
    Closing {
        /// The command.
        seq: u64,
        /// The command's deadline (monotonic ns; 0: none).
        deadline_ns: u64,
    },
}

/// The adapter's state.
#[derive(Debug)]
pub struct Machine {
    settings: Settings,
    tf: TfBuffer,
    camera: Option<CameraIntrinsics>,
    image: Option<Image>,
    last_image_mono_ns: u64,
    palm: Option<Pose7>,
    last_done: u64,
    gripper_closed: bool,
    frames: u64,
    goals: u64,
    phase: Phase,
    safe: Option<(RobotFault, String)>,
    last_bad: Option<String>,
    joints: Liveness,
    gripper_opening_rad: Option<f64>,
    wrench: Liveness,
    /// The latest wrist force (N, the sensor's frame).
    force_n: Option<[f64; 3]>,
    /// The force before the command out, while one is out.
    force_bias_n: Option<[f64; 3]>,
    /// The largest contact force measured during the latest command (N).
    peak_contact_n: f64,
    /// The guarded grasp in progress.
    descent: Option<DescentRun>,
}

impl Machine {
    /// A machine started at `start_mono_ns` / `start_ros_ns`, settling for the first view.
    pub fn new(settings: Settings, start_mono_ns: u64, start_ros_ns: i64) -> Self {
        Machine {
            settings,
            tf: TfBuffer::new(TF_CACHE_NS),
            camera: None,
            image: None,
            last_image_mono_ns: start_mono_ns,
            palm: None,
            last_done: 0,
            gripper_closed: false,
            frames: 0,
            goals: 0,
            phase: Phase::Settle {
                seq: 0,
                after_ros_ns: start_ros_ns,
                view: true,
                first_image_mono_ns: None,
            },
            safe: None,
            last_bad: None,
            joints: Liveness::new(start_mono_ns),
            gripper_opening_rad: None,
            wrench: Liveness::new(start_mono_ns),
            force_n: None,
            force_bias_n: None,
            peak_contact_n: 0.0,
            descent: None,
        }
    }

    /// The phase.
    pub fn phase(&self) -> Phase {
        self.phase
    }

    /// The safe state's fault and reason, once entered.
    pub fn safe_state(&self) -> Option<&(RobotFault, String)> {
        self.safe.as_ref()
    }

    /// The latest usable image.
    pub fn image(&self) -> Option<&Image> {
        self.image.as_ref()
    }

    /// Frames published, goals sent, the last command done.
    pub fn counts(&self) -> (u64, u64, u64) {
        (self.frames, self.goals, self.last_done)
    }

    /// Whether a motion command is handled now (idle, or in the safe state, which answers
    /// every command with its fault).
    pub fn accepts_commands(&self) -> bool {
        self.safe.is_some() || self.phase == Phase::Idle
    }

    /// Adds the transforms of a `/tf` or `/tf_static` message; a bad one is skipped and named.
    pub fn on_tf(&mut self, msg: &tf2_msgs::TFMessage, is_static: bool) -> Vec<TfInsertError> {
        let mut errors = Vec::new();
        for t in &msg.transforms {
            let (tr, r) = (&t.transform.translation, &t.transform.rotation);
            if let Err(e) = self.tf.insert_raw(
                &t.header.frame_id,
                &t.child_frame_id,
                convert::stamp_ns(&t.header.stamp),
                [tr.x, tr.y, tr.z],
                [r.x, r.y, r.z, r.w],
                is_static,
            ) {
                errors.push(e);
            }
        }
        errors
    }

    /// Takes a camera_info.
    pub fn on_camera_info(&mut self, info: &sensor_msgs::CameraInfo) -> Result<(), BadMessage> {
        self.camera = Some(convert::intrinsics(info, &self.settings.camera_info_topic)?);
        Ok(())
    }

    /// Takes an image; an unusable one is refused (and does not count as the camera alive).
    pub fn on_image(&mut self, image: Image) -> Result<(), BadMessage> {
        if let Err(e) = convert::rgb8_view(&image.msg, &self.settings.image_topic) {
            self.last_bad = Some(e.to_string());
            return Err(e);
        }
        self.last_image_mono_ns = image.received_mono_ns;
        self.image = Some(image);
        Ok(())
    }

    /// Takes a joint state received at `received_mono_ns`: the driver is alive, and the
    /// gripper's opening is its `gripper_joint` position (when it carries that joint). One whose
    /// positions do not match its names, or with a non-finite gripper position, is refused and
    /// does not count as alive.
    pub fn on_joint_states(
        &mut self,
        msg: &sensor_msgs::JointState,
        received_mono_ns: u64,
    ) -> Result<(), BadMessage> {
        let topic = &self.settings.joint_states_topic;
        let refuse = |field, reason: String| BadMessage {
            topic: topic.clone(),
            field,
            reason,
        };
        let checked = if !msg.position.is_empty() && msg.position.len() != msg.name.len() {
            Err(refuse(
                "position",
                format!(
                    "has {} values for {} names",
                    msg.position.len(),
                    msg.name.len()
                ),
            ))
        } else {
            let gripper = msg
                .name
                .iter()
                .position(|n| *n == self.settings.gripper_joint)
                .and_then(|i| msg.position.get(i).copied());
            match gripper {
                Some(p) if !p.is_finite() => Err(refuse(
                    "position",
                    format!("of {} is {p}", self.settings.gripper_joint),
                )),
                other => Ok(other),
            }
        };
        match checked {
            Ok(gripper) => {
                self.joints.alive(received_mono_ns);
                if gripper.is_some() {
                    self.gripper_opening_rad = gripper;
                }
                Ok(())
            }
            Err(e) => {
                self.joints.last_bad = Some(e.to_string());
                Err(e)
            }
        }
    }

    /// Takes a wrist wrench received at `received_mono_ns`; while a hand goal or gripper
    /// command is out, a force beyond `max_contact_force_n` from the bias ends in the safe
    /// state. A non-finite force is refused and does not count as alive.
    pub fn on_wrench(
        &mut self,
        msg: &geometry_msgs::WrenchStamped,
        received_mono_ns: u64,
        out: &mut Vec<Action>,
    ) -> Result<(), BadMessage> {
        let f = &msg.wrench.force;
        let force = [f.x, f.y, f.z];
        if !force.iter().all(|v| v.is_finite()) {
            let e = BadMessage {
                topic: self.settings.wrench_topic.clone(),
                field: "wrench.force",
                reason: format!("is not finite: {force:?}"),
            };
            self.wrench.last_bad = Some(e.to_string());
            return Err(e);
        }
        self.wrench.alive(received_mono_ns);
        self.force_n = Some(force);
        let Some(bias) = self.force_bias_n else {
            return Ok(());
        };
        let contact_n = (0..3)
            .map(|i| (force[i] - bias[i]).powi(2))
            .sum::<f64>()
            .sqrt();
        self.peak_contact_n = self.peak_contact_n.max(contact_n);
        if contact_n > self.settings.max_contact_force_n {
            let during = match self.phase {
                Phase::Moving { seq, .. } => format!("the hand goal of command {seq}"),
                Phase::Closing { seq, .. } => format!("the gripper close of command {seq}"),
                Phase::Descending { seq, .. } | Phase::Lifting { seq, .. } => {
                    format!("the guarded descent of command {seq}")
                }
                _ => "a command".into(),
            };
            let reason = format!(
                "contact force {contact_n:.1} N on {} during {during} exceeds the limit of {:.1} N",
                self.settings.wrench_topic, self.settings.max_contact_force_n
            );
            self.enter_safe(RobotFault::ContactForce, reason, out);
            return Ok(());
        }
        if let (Phase::Descending { seq, .. }, Some(run)) = (self.phase, self.descent.as_mut()) {
            let stamp_ns = convert::stamp_ns(&msg.header.stamp);
            if run
                .at_rest_since_ros_ns
                .is_some_and(|since| stamp_ns >= since)
            {
                for (s, f) in run.sum.iter_mut().zip(force) {
                    *s += f;
                }
                run.read += 1;
                let samples = self.settings.descent.map_or(1, |d| d.samples);
                if run.read >= samples {
                    let mean = run.sum.map(|s| s / run.read as f64);
                    self.descent_step(seq, mean, out);
                }
            }
        }
        Ok(())
    }

    /// The force at rest `mean` was read in the guarded descent of command `seq`: the tare at
    /// the start, else a contact (to the closing height), the end of the travel (the safe
    /// state) or the next step down.
    fn descent_step(&mut self, seq: u64, mean: [f64; 3], out: &mut Vec<Action>) {
        let (Some(d), Some(mut run)) = (self.settings.descent, self.descent) else {
            return;
        };
        let plan = d.plan;
        run.at_rest_since_ros_ns = None;
        run.sum = [0.0; 3];
        run.read = 0;
        let start = run.start.translation();
        let at = |down_m: f64| {
            Pose::<World, Palm>::from_parts(
                start - nalgebra::Vector3::new(0.0, 0.0, down_m),
                run.start.rotation(),
            )
        };
        let travel_m = plan.start_above_m + plan.max_below_m;
        let down_m = run.steps as f64 * d.step_m;
        let target = match run.tare {
            None => {
                run.tare = Some(mean);
                run.steps = 1;
                at(d.step_m.min(travel_m))
            }
            Some(tare) => {
                let rise_n = (0..3)
                    .map(|i| (mean[i] - tare[i]).powi(2))
                    .sum::<f64>()
                    .sqrt();
                if rise_n > plan.contact_force_n {
                    // The fingertips are rise / stiffness in: end `press_m` in.
                    let depth_m = rise_n / plan.contact_stiffness_n_per_m;
                    self.descent = Some(run);
                    let target = at(down_m - depth_m + plan.press_m);
                    if self.guarded_goal(seq, &target, out) {
                        let Phase::Descending { deadline_ns, .. } = self.phase else {
                            return;
                        };
                        self.phase = Phase::Lifting { seq, deadline_ns };
                    }
                    return;
                }
                if down_m >= travel_m - 1e-9 {
                    let reason = format!(
                        "no contact in the guarded descent of command {seq}: {:.0} mm below the \
                         planned fingertips, the force {rise_n:.1} N over the tare (a contact is \
                         {:.1} N); the gripper stays open",
                        plan.max_below_m * 1e3,
                        plan.contact_force_n
                    );
                    self.descent = Some(run);
                    self.enter_safe(RobotFault::NoContact, reason, out);
                    return;
                }
                run.steps += 1;
                at((run.steps as f64 * d.step_m).min(travel_m))
            }
        };
        self.descent = Some(run);
        self.guarded_goal(seq, &target, out);
    }

    /// Sends a goal of the guarded descent, within the workspace box (else the safe state).
    fn guarded_goal(
        &mut self,
        seq: u64,
        target: &Pose<World, Palm>,
        out: &mut Vec<Action>,
    ) -> bool {
        let p = target.translation_array();
        if !self.settings.limits.contains(p) {
            let reason = format!(
                "command {seq}: the guarded descent's goal ({:.3}, {:.3}, {:.3}) m is outside the \
                 workspace",
                p[0], p[1], p[2]
            );
            self.enter_safe(RobotFault::OutsideWorkspace, reason, out);
            return false;
        }
        self.goals += 1;
        out.push(Action::Goal {
            seq,
            world_from_palm: dlo_ipc::convert::pose_to_wire(target),
        });
        true
    }

    /// A command goes out now: the force at rest is the bias of its contact check.
    fn start_contact_check(&mut self) {
        self.force_bias_n = self.force_n;
        self.peak_contact_n = 0.0;
    }

    /// Enters the safe state (once) and reports it.
    fn enter_safe(&mut self, fault: RobotFault, reason: String, out: &mut Vec<Action>) {
        if self.safe.is_some() {
            return;
        }
        self.safe = Some((fault, reason.clone()));
        out.push(Action::State(self.state(fault.as_u32())));
        out.push(Action::SafeState { fault, reason });
    }

    fn state(&self, fault: u32) -> RobotState {
        RobotState::new(
            dlo_ipc::monotonic_ns(),
            self.last_done,
            self.palm.unwrap_or(Pose7::IDENTITY),
            false,
            self.gripper_closed,
            fault,
        )
    }

    /// The run-stop's state.
    pub fn on_runstop(&mut self, pressed: bool, topic: &str, out: &mut Vec<Action>) {
        if pressed {
            self.enter_safe(
                RobotFault::RunStop,
                format!("run-stop pressed ({topic})"),
                out,
            );
        }
    }

    /// The ROS master stopped answering (`reason`: how).
    pub fn on_master_lost(&mut self, reason: &str, out: &mut Vec<Action>) {
        self.enter_safe(
            RobotFault::MasterLost,
            format!("ROS master lost: {reason}"),
            out,
        );
    }

    /// The robot side's result of the hand goal out (`ok`: reached), at ROS time `now_ros_ns`.
    pub fn on_goal_result(&mut self, ok: bool, now_ros_ns: i64, out: &mut Vec<Action>) {
        let (seq, deadline_ns) = match self.phase {
            Phase::Moving {
                seq, deadline_ns, ..
            }
            | Phase::Descending { seq, deadline_ns }
            | Phase::Lifting { seq, deadline_ns } => (seq, deadline_ns),
            _ => return,
        };
        if self.safe.is_some() {
            return;
        }
        if !ok {
            self.enter_safe(
                RobotFault::GoalFailed,
                format!("the robot did not reach the hand goal of command {seq}"),
                out,
            );
            return;
        }
        let close = |m: &mut Self, out: &mut Vec<Action>| {
            out.push(Action::Gripper { seq, close: true });
            m.phase = Phase::Closing { seq, deadline_ns };
            // The arm is at rest at the grasp pose: the hand's weight there is the new bias.
            m.start_contact_check();
        };
        match self.phase {
            Phase::Moving { grasp: true, .. } if self.descent.is_some() => {
                // At rest at the descent's start: its bias, and the tare is read next.
                self.start_contact_check();
                self.phase = Phase::Descending { seq, deadline_ns };
                if let Some(run) = self.descent.as_mut() {
                    run.at_rest_since_ros_ns = Some(now_ros_ns);
                }
            }
            Phase::Moving { grasp: true, .. } | Phase::Lifting { .. } => close(self, out),
            Phase::Descending { .. } => {
                if let Some(run) = self.descent.as_mut() {
                    run.at_rest_since_ros_ns = Some(now_ros_ns);
                }
            }
            _ => {
                self.force_bias_n = None;
                self.phase = Phase::Settle {
                    seq,
                    after_ros_ns: now_ros_ns,
                    view: true,
                    first_image_mono_ns: None,
                };
            }
        }
    }

    /// The robot side's result of the gripper command out (`ok`: done).
    pub fn on_gripper_result(&mut self, ok: bool, now_ros_ns: i64, out: &mut Vec<Action>) {
        let Phase::Closing { seq, .. } = self.phase else {
            return;
        };
        if self.safe.is_some() {
            return;
        }
        if !ok {
            self.enter_safe(
                RobotFault::GoalFailed,
                format!("the gripper did not close for command {seq}"),
                out,
            );
            return;
        }
        self.gripper_closed = true;
        self.force_bias_n = None;
        self.descent = None;
        self.phase = Phase::Settle {
            seq,
            after_ros_ns: now_ros_ns,
            view: false,
            first_image_mono_ns: None,
        };
    }

    /// A motion command, taken up at `now_mono_ns` (call only when
    /// [`Machine::accepts_commands`]).
    ///
    /// A command already past its deadline is refused without a goal (`GoalFailed`), as the
    /// simulated robot refuses it: the rt-loop gave up waiting at that deadline and is in the
    /// safe state, so a command held up on the way (a stalled process, a full queue) must not
    /// move the robot late — its `Stop` may not have been sent yet.
    pub fn on_command(&mut self, command: &MotionCommand, now_mono_ns: u64, out: &mut Vec<Action>) {
        if let Some((fault, _)) = &self.safe {
            out.push(Action::State(self.state(fault.as_u32())));
            return;
        }
        if command.deadline_ns != 0 && now_mono_ns > command.deadline_ns {
            let late_ms = (now_mono_ns - command.deadline_ns) as f64 * 1e-6;
            let reason = format!(
                "command {} arrived {late_ms:.1} ms past its deadline: not executed",
                command.seq
            );
            self.enter_safe(RobotFault::GoalFailed, reason, out);
            return;
        }
        let palm = self.palm.map_or([f64::NAN; 3], |p| p.translation);
        match self.settings.limits.check(command, palm) {
            Err(refusal) => self.enter_safe(refusal.fault(), refusal.to_string(), out),
            Ok(Checked::Stop) => out.push(Action::State(self.state(0))),
            Ok(_) if self.gripper_closed => out.push(Action::State(self.state(0))),
            Ok(Checked::Move(target)) => self.send(command, target, false, out),
            Ok(Checked::Grasp(target)) => match self.settings.descent {
                None => self.send(command, target, true, out),
                Some(d) => {
                    // Guarded: first to `start_above_m` above the planned pose.
                    let start = Pose::from_parts(
                        target.translation()
                            + nalgebra::Vector3::new(0.0, 0.0, d.plan.start_above_m),
                        target.rotation(),
                    );
                    let p = start.translation_array();
                    if !self.settings.limits.contains(p) {
                        let reason = format!(
                            "command {}: the guarded descent's start ({:.3}, {:.3}, {:.3}) m is \
                             outside the workspace",
                            command.seq, p[0], p[1], p[2]
                        );
                        self.enter_safe(RobotFault::OutsideWorkspace, reason, out);
                        return;
                    }
                    self.descent = Some(DescentRun {
                        start,
                        steps: 0,
                        tare: None,
                        at_rest_since_ros_ns: None,
                        sum: [0.0; 3],
                        read: 0,
                    });
                    self.send(command, start, true, out);
                }
            },
        }
    }

    fn send(
        &mut self,
        command: &MotionCommand,
        target: Pose<World, Palm>,
        grasp: bool,
        out: &mut Vec<Action>,
    ) {
        self.goals += 1;
        self.start_contact_check();
        out.push(Action::Goal {
            seq: command.seq,
            world_from_palm: dlo_ipc::convert::pose_to_wire(&target),
        });
        self.phase = Phase::Moving {
            seq: command.seq,
            grasp,
            deadline_ns: command.deadline_ns,
        };
    }

    /// The passing of time: the camera's, the joint states' and the wrench's silence, the
    /// command's deadline, and the settling (TF at the new image's stamp).
    pub fn tick(&mut self, now_mono_ns: u64, out: &mut Vec<Action>) {
        if self.safe.is_some() {
            return;
        }
        let s = &self.settings;
        let driver = self
            .joints
            .silent(
                "joint states",
                &s.joint_states_topic,
                now_mono_ns,
                s.joint_states_timeout_ns,
            )
            .or_else(|| {
                self.wrench.silent(
                    "wrist wrench",
                    &s.wrench_topic,
                    now_mono_ns,
                    s.wrench_timeout_ns,
                )
            });
        if let Some(reason) = driver {
            self.enter_safe(RobotFault::RobotSilent, reason, out);
            return;
        }
        let silent_ns = now_mono_ns.saturating_sub(self.last_image_mono_ns);
        if silent_ns > self.settings.camera_timeout_ns {
            let mut reason = format!(
                "camera silent: no usable image on {} for {} ms",
                self.settings.image_topic,
                silent_ns / 1_000_000
            );
            if let Some(bad) = &self.last_bad {
                reason.push_str(&format!(" (last refused: {bad})"));
            }
            self.enter_safe(RobotFault::CameraSilent, reason, out);
            return;
        }
        match self.phase {
            Phase::Moving {
                seq, deadline_ns, ..
            }
            | Phase::Descending { seq, deadline_ns }
            | Phase::Lifting { seq, deadline_ns }
            | Phase::Closing { seq, deadline_ns }
                if deadline_ns != 0 && now_mono_ns > deadline_ns =>
            {
                self.enter_safe(
                    RobotFault::GoalFailed,
                    format!("no result for command {seq} by its deadline"),
                    out,
                );
            }
            Phase::Settle {
                seq,
                after_ros_ns,
                view,
                first_image_mono_ns,
            } => self.settle(
                seq,
                after_ros_ns,
                view,
                first_image_mono_ns,
                now_mono_ns,
                out,
            ),
            _ => {}
        }
    }

    fn settle(
        &mut self,
        seq: u64,
        after_ros_ns: i64,
        view: bool,
        first_image_mono_ns: Option<u64>,
        now_mono_ns: u64,
        out: &mut Vec<Action>,
    ) {
        let s = &self.settings;
        // No state, and so no command, before the driver has spoken (the timeouts bound this).
        if !self.joints.seen || !self.wrench.seen {
            return;
        }
        let Some(image) = self.image.as_ref().filter(|i| i.stamp_ns() >= after_ros_ns) else {
            return;
        };
        let first = first_image_mono_ns.unwrap_or(image.received_mono_ns);
        if first_image_mono_ns.is_none() {
            self.phase = Phase::Settle {
                seq,
                after_ros_ns,
                view,
                first_image_mono_ns: Some(first),
            };
        }
        let waited = now_mono_ns.saturating_sub(first);
        let stamp = image.stamp_ns();
        let lookup = |frame: &str| -> Result<nalgebra::Isometry3<f64>, TfError> {
            self.tf.lookup(&s.map_frame, frame, stamp, s.max_tf_age_ns)
        };
        let poses = lookup(&s.palm_frame).and_then(|palm| Ok((palm, lookup(&s.camera_frame)?)));
        let (palm, camera) = match poses {
            Ok(p) => p,
            Err(e) => {
                if waited > s.tf_wait_ns {
                    let reason = format!(
                        "stale TF at the image stamp after {} ms: {e}",
                        waited / 1_000_000
                    );
                    self.enter_safe(RobotFault::StaleTf, reason, out);
                }
                return;
            }
        };
        let intrinsics = match self.camera {
            Some(c) if c.width == image.msg.width && c.height == image.msg.height => c,
            other => {
                if waited > s.tf_wait_ns {
                    let reason = match other {
                        None => format!("camera silent: no camera_info on {}", s.camera_info_topic),
                        Some(c) => format!(
                            "{}: camera_info is {} x {}, the image {} x {}",
                            s.camera_info_topic,
                            c.width,
                            c.height,
                            image.msg.width,
                            image.msg.height
                        ),
                    };
                    self.enter_safe(RobotFault::CameraSilent, reason, out);
                }
                return;
            }
        };
        let capture_mono_ns = image.capture_mono_ns();
        let header = FrameHeader::new(
            self.frames,
            capture_mono_ns,
            image.msg.width,
            image.msg.height,
            ImageEncoding::Rgb8,
            convert::pose7::<World, CameraOptical>(&camera),
            intrinsics,
        );
        self.palm = Some(convert::pose7::<World, Palm>(&palm));
        self.last_done = seq;
        self.phase = Phase::Idle;
        out.push(Action::State(self.state(0)));
        if view {
            self.frames += 1;
            out.push(Action::Frame(header));
        }
    }

    /// The status: whether in the safe state, the message, and key–value details.
    pub fn status(&self) -> (bool, String, Vec<(&'static str, String)>) {
        let message = match &self.safe {
            Some((_, reason)) => format!("safe state: {reason}"),
            None => match self.phase {
                Phase::Settle { seq, .. } => format!("settling after command {seq}"),
                Phase::Idle => "waiting for a motion command".into(),
                Phase::Moving { seq, .. } => format!("hand goal of command {seq} out"),
                Phase::Descending { seq, .. } => {
                    let steps = self.descent.map_or(0, |d| d.steps);
                    format!("guarded descent of command {seq}, step {steps}")
                }
                Phase::Lifting { seq, .. } => {
                    format!("contact felt in command {seq}: to the closing height")
                }
                Phase::Closing { seq, .. } => format!("closing the gripper for command {seq}"),
            },
        };
        let fault = self.safe.as_ref().map_or(0, |(f, _)| f.as_u32());
        let values = vec![
            ("frames", self.frames.to_string()),
            ("goals", self.goals.to_string()),
            ("last_done_seq", self.last_done.to_string()),
            ("fault", fault.to_string()),
            ("gripper_closed", self.gripper_closed.to_string()),
            (
                "gripper_opening_rad",
                self.gripper_opening_rad
                    .map_or_else(|| "unknown".into(), |p| format!("{p:.4}")),
            ),
            (
                "peak_contact_force_n",
                format!("{:.2}", self.peak_contact_n),
            ),
        ];
        (self.safe.is_some(), message, values)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msg::{geometry_msgs, std_msgs};
    use shm_schema::MotionKind;

    const MS: u64 = 1_000_000;
    const DOWN: [f64; 4] = [1.0, 0.0, 0.0, 0.0];

    fn settings() -> Settings {
        Settings {
            limits: GoalLimits {
                workspace_min: [0.0, -0.6, 0.3],
                workspace_max: [1.1, 0.6, 1.35],
                max_step_m: 0.5,
            },
            map_frame: "map".into(),
            palm_frame: "hand_palm_link".into(),
            camera_frame: "hand_camera_frame".into(),
            image_topic: "/image".into(),
            camera_info_topic: "/info".into(),
            max_tf_age_ns: 200 * MS as i64,
            tf_wait_ns: 500 * MS,
            camera_timeout_ns: 2_000 * MS,
            joint_states_topic: "/joints".into(),
            wrench_topic: "/wrench".into(),
            gripper_joint: "hand_motor_joint".into(),
            joint_states_timeout_ns: 1_000 * MS,
            wrench_timeout_ns: 1_000 * MS,
            max_contact_force_n: 20.0,
            descent: None,
        }
    }

    fn joints(names: &[&str], position: &[f64]) -> sensor_msgs::JointState {
        sensor_msgs::JointState {
            name: names.iter().map(|n| n.to_string()).collect(),
            position: position.to_vec(),
            ..Default::default()
        }
    }

    fn wrench(force: [f64; 3], stamp_ns: i64) -> geometry_msgs::WrenchStamped {
        let mut w = geometry_msgs::WrenchStamped::default();
        w.header.stamp = rosrust::Time::from_nanos(stamp_ns);
        w.wrench.force = geometry_msgs::Vector3 {
            x: force[0],
            y: force[1],
            z: force[2],
        };
        w
    }

    /// The raw wrist force at rest: an offset and the hand's weight, 28 N in all (beyond the
    /// limit itself: only the difference to it counts).
    const AT_REST: [f64; 3] = [3.0, -4.0, -27.4];

    /// The wrench `delta` away from [`AT_REST`], received at `mono_ns` and stamped then (the
    /// tests' ROS time runs with their monotonic clock).
    fn push(m: &mut Machine, delta: [f64; 3], mono_ns: u64) -> Vec<Action> {
        push_stamped(m, delta, mono_ns, mono_ns as i64)
    }

    /// [`push`] with its own stamp (ROS ns).
    fn push_stamped(m: &mut Machine, delta: [f64; 3], mono_ns: u64, stamp_ns: i64) -> Vec<Action> {
        let mut out = Vec::new();
        let f = [0, 1, 2].map(|i| AT_REST[i] + delta[i]);
        m.on_wrench(&wrench(f, stamp_ns), mono_ns, &mut out)
            .unwrap();
        out
    }

    fn tf(
        parent: &str,
        child: &str,
        stamp_ns: i64,
        t: [f64; 3],
        q: [f64; 4],
    ) -> tf2_msgs::TFMessage {
        let mut m = geometry_msgs::TransformStamped::default();
        m.header.frame_id = parent.into();
        m.header.stamp = rosrust::Time::from_nanos(stamp_ns);
        m.child_frame_id = child.into();
        m.transform.translation = geometry_msgs::Vector3 {
            x: t[0],
            y: t[1],
            z: t[2],
        };
        m.transform.rotation = geometry_msgs::Quaternion {
            x: q[0],
            y: q[1],
            z: q[2],
            w: q[3],
        };
        tf2_msgs::TFMessage {
            transforms: vec![m],
        }
    }

    fn image(stamp_ns: i64, mono_ns: u64) -> Image {
        let msg = sensor_msgs::Image {
            header: std_msgs::Header {
                stamp: rosrust::Time::from_nanos(stamp_ns),
                ..Default::default()
            },
            width: 4,
            height: 2,
            encoding: "rgb8".into(),
            step: 12,
            data: vec![7; 24],
            ..Default::default()
        };
        Image {
            msg,
            received_mono_ns: mono_ns,
            received_ros_ns: mono_ns as i64,
        }
    }

    fn info() -> sensor_msgs::CameraInfo {
        sensor_msgs::CameraInfo {
            width: 4,
            height: 2,
            K: [5.0, 0.0, 1.5, 0.0, 5.0, 0.5, 0.0, 0.0, 1.0],
            ..Default::default()
        }
    }

    /// A machine started at time 0 whose palm is at `palm` in TF from 0 to `until_ns` (ROS ns
    /// = monotonic ns here), the camera mounted 5 cm along the palm's z.
    fn machine(palm: [f64; 3], until_ns: i64) -> Machine {
        let mut m = Machine::new(settings(), 0, 0);
        m.on_tf(
            &tf(
                "hand_palm_link",
                "hand_camera_frame",
                0,
                [0.0, 0.0, 0.05],
                [0.0, 0.0, 0.0, 1.0],
            ),
            true,
        );
        for stamp in (0..=until_ns).step_by(10 * MS as usize) {
            m.on_tf(&tf("map", "hand_palm_link", stamp, palm, DOWN), false);
        }
        m.on_camera_info(&info()).unwrap();
        m.on_joint_states(
            &joints(&["arm_lift_joint", "hand_motor_joint"], &[0.1, 1.2]),
            0,
        )
        .unwrap();
        assert_eq!(push(&mut m, [0.0; 3], 0), []);
        m
    }

    /// [`machine`] after its first state and view (at 100 ms).
    fn started(palm: [f64; 3], until_ns: i64) -> Machine {
        let mut m = machine(palm, until_ns);
        m.on_image(image(100 * MS as i64, 100 * MS)).unwrap();
        assert_eq!(step(&mut m, 100 * MS).len(), 2);
        m
    }

    /// The driver's joint states and wrench (at rest) at `mono_ns`.
    fn alive(m: &mut Machine, mono_ns: u64) {
        m.on_joint_states(&joints(&[], &[]), mono_ns).unwrap();
        push(m, [0.0; 3], mono_ns);
    }

    fn fault_of(out: &[Action]) -> Option<(RobotFault, &str)> {
        out.iter().find_map(|a| match a {
            Action::SafeState { fault, reason } => Some((*fault, reason.as_str())),
            _ => None,
        })
    }

    fn command(seq: u64, kind: MotionKind, t: [f64; 3], deadline_ns: u64) -> MotionCommand {
        let pose = Pose7 {
            translation: t,
            rotation_xyzw: DOWN,
        };
        MotionCommand::new(seq, 0, kind, pose, deadline_ns)
    }

    fn step(m: &mut Machine, now_ns: u64) -> Vec<Action> {
        let mut out = Vec::new();
        m.tick(now_ns, &mut out);
        out
    }

    fn guarded() -> StepDescent {
        StepDescent {
            plan: dlo_core::config::Config::default_config()
                .grasp
                .descent
                .unwrap(),
            step_m: 0.003,
            samples: 2,
        }
    }

    /// The goals' z in `out`.
    fn goal_z(out: &[Action]) -> Vec<f64> {
        out.iter()
            .filter_map(|a| match a {
                Action::Goal {
                    world_from_palm, ..
                } => Some(world_from_palm.translation[2]),
                _ => None,
            })
            .collect()
    }

    /// A machine started (at ROS time `start_ros_ns`) with the guarded descent, given the grasp
    /// command 1 to `palm`; the actions it answered with.
    fn guarded_grasp(start_ros_ns: i64, palm: [f64; 3]) -> (Machine, Vec<Action>) {
        let mut m = started([0.4, 0.0, 0.9], start_ros_ns);
        m.settings.descent = Some(guarded());
        let mut out = Vec::new();
        m.on_command(&command(1, MotionKind::Grasp, palm, 0), 0, &mut out);
        (m, out)
    }

    /// Walks a guarded grasp at z `planned_z` down onto a table that the fingertips meet with
    /// the palm at `surface_z` (2000 N/m: the wrench rises along z when they press); returns the
    /// z of every goal, the actions at the end and the machine.
    fn walk_descent(planned_z: f64, surface_z: f64) -> (Vec<f64>, Vec<Action>, Machine) {
        let (mut m, mut out) = guarded_grasp(5_000 * MS as i64, [0.5, 0.0, planned_z]);
        let mut zs = goal_z(&out);
        let mut z = *zs.last().unwrap();
        let mut t = 200 * MS;
        for _ in 0..100 {
            out.clear();
            // The goal reached; two wrenches at rest there.
            m.on_goal_result(true, t as i64, &mut out);
            if matches!(m.phase(), Phase::Closing { .. }) {
                break;
            }
            let press = (surface_z - z).max(0.0);
            for _ in 0..2 {
                t += 10 * MS;
                out.extend(push(&mut m, [0.0, 0.0, 2000.0 * press], t));
            }
            let new = goal_z(&out);
            if new.is_empty() {
                break;
            }
            zs.extend(&new);
            z = *new.last().unwrap();
        }
        (zs, out, m)
    }

    #[test]
    fn a_guarded_grasp_steps_down_until_the_force_rises_then_closes_press_m_into_the_table() {
        // Planned 20 mm above the surface: the start 40 mm above the plan, 3 mm steps.
        let surface = 0.600;
        let (zs, out, m) = walk_descent(surface + 0.020, surface);
        assert!((zs[0] - (surface + 0.060)).abs() < 1e-12, "{zs:?}");
        for w in zs[..zs.len() - 1].windows(2) {
            assert!((w[0] - w[1] - 0.003).abs() < 1e-9, "3 mm steps: {zs:?}");
        }
        // The step that first presses 3 N (1.5 mm) in: at most one step past the surface.
        let deepest = zs[zs.len() - 2];
        assert!(
            surface - deepest > 0.0015 && surface - deepest <= 0.0045,
            "{zs:?}"
        );
        // The closing height: `press_m` (1 mm) into the surface, read from the force.
        let close_z = *zs.last().unwrap();
        assert!((close_z - (surface - 0.001)).abs() < 1e-9, "{close_z}");
        assert_eq!(
            out,
            [Action::Gripper {
                seq: 1,
                close: true
            }]
        );
        assert!(matches!(m.phase(), Phase::Closing { seq: 1, .. }));
        assert!(m.safe_state().is_none());
    }

    #[test]
    fn a_wrench_stamped_before_the_arm_came_to_rest_is_not_read_in_the_descent() {
        let (mut m, mut out) = guarded_grasp(5_000 * MS as i64, [0.5, 0.0, 0.620]);
        // At the start (its result at 200 ms): the tare from two wrenches at rest.
        out.clear();
        m.on_goal_result(true, (200 * MS) as i64, &mut out);
        out.extend(push(&mut m, [0.0; 3], 210 * MS));
        out.extend(push(&mut m, [0.0; 3], 220 * MS));
        let first = goal_z(&out);
        assert_eq!(first.len(), 1, "{out:?}");
        // The first step's result at 300 ms. A wrench of 8 N measured while the arm was still
        // moving (stamped 295 ms) arrives after it: averaged with one at rest it would read 4 N,
        // a contact (over 3 N). It is not read; the two at rest say no contact: a step down.
        out.clear();
        m.on_goal_result(true, (300 * MS) as i64, &mut out);
        let stale = (295 * MS) as i64;
        out.extend(push_stamped(&mut m, [0.0, 0.0, 8.0], 301 * MS, stale));
        out.extend(push(&mut m, [0.0; 3], 310 * MS));
        assert_eq!(
            goal_z(&out),
            Vec::<f64>::new(),
            "one wrench at rest read so far"
        );
        out.extend(push(&mut m, [0.0; 3], 320 * MS));
        let next = goal_z(&out);
        assert_eq!(next.len(), 1, "{out:?}");
        assert!(
            (first[0] - next[0] - 0.003).abs() < 1e-9,
            "another 3 mm down, not the closing height: {first:?} then {next:?}"
        );
        assert!(m.safe_state().is_none());
    }

    #[test]
    fn a_guarded_descent_that_feels_nothing_ends_in_the_safe_state_with_the_gripper_open() {
        // The surface 100 mm below the plan: the descent gives up 40 mm below it.
        let (zs, out, m) = walk_descent(0.700, 0.600);
        let deepest = *zs.last().unwrap();
        assert!((deepest - (0.700 - 0.040)).abs() < 1e-9, "{zs:?}");
        let (fault, reason) = fault_of(&out).expect("the safe state");
        assert_eq!(fault, RobotFault::NoContact);
        assert!(
            reason.contains("no contact in the guarded descent of command 1: 40 mm"),
            "{reason}"
        );
        assert!(!out.iter().any(|a| matches!(a, Action::Gripper { .. })));
        assert!(m.safe_state().is_some());
    }

    #[test]
    fn a_guarded_descent_whose_start_leaves_the_workspace_is_refused() {
        // 1.33 m is inside the box (1.35), its start 40 mm higher is not.
        let (_, out) = guarded_grasp(1_000 * MS as i64, [0.5, 0.0, 1.33]);
        let (fault, reason) = fault_of(&out).expect("the safe state");
        assert_eq!(fault, RobotFault::OutsideWorkspace);
        assert!(reason.contains("guarded descent's start"), "{reason}");
        assert!(goal_z(&out).is_empty(), "no goal sent");
    }

    #[test]
    fn the_first_image_with_tf_at_its_stamp_gives_the_first_state_and_frame() {
        let mut m = machine([0.4, 0.0, 0.9], 1_000 * MS as i64);
        assert_eq!(step(&mut m, 10 * MS), [], "no image yet");
        m.on_image(image(105 * MS as i64, 110 * MS)).unwrap();
        let out = step(&mut m, 120 * MS);
        let [Action::State(s), Action::Frame(h)] = out.as_slice() else {
            panic!("{out:?}")
        };
        assert_eq!((s.last_done_seq, s.fault), (0, 0));
        assert_eq!(s.world_from_palm.translation, [0.4, 0.0, 0.9]);
        // The camera 5 cm along the palm's z, which points down.
        let t = h.world_from_camera.translation;
        assert!(
            (t[0] - 0.4).abs() < 1e-12 && (t[2] - 0.85).abs() < 1e-12,
            "{t:?}"
        );
        assert_eq!((h.frame_id, h.stamp_ns, h.camera.fx), (0, 105 * MS, 5.0));
        assert_eq!(m.phase(), Phase::Idle);
    }

    #[test]
    fn a_move_waits_for_its_result_and_an_image_after_it() {
        let mut m = machine([0.4, 0.0, 0.9], 2_000 * MS as i64);
        m.on_image(image(100 * MS as i64, 100 * MS)).unwrap();
        step(&mut m, 100 * MS);
        let mut out = Vec::new();
        m.on_command(
            &command(1, MotionKind::Move, [0.5, 0.0, 0.8], 0),
            0,
            &mut out,
        );
        assert_eq!(
            out,
            [Action::Goal {
                seq: 1,
                world_from_palm: Pose7 {
                    translation: [0.5, 0.0, 0.8],
                    rotation_xyzw: DOWN
                }
            }]
        );
        assert!(!m.accepts_commands());
        out.clear();
        m.on_goal_result(true, 500 * MS as i64, &mut out);
        // The image from before the result shows the robot moving: not used.
        assert_eq!(step(&mut m, 510 * MS), []);
        m.on_image(image(520 * MS as i64, 520 * MS)).unwrap();
        let out = step(&mut m, 530 * MS);
        assert!(
            matches!(out.as_slice(), [Action::State(s), Action::Frame(h)] if s.last_done_seq == 1 && h.frame_id == 1),
            "{out:?}"
        );
    }

    #[test]
    fn a_grasp_closes_the_gripper_and_reports_without_a_frame() {
        let mut m = machine([0.4, 0.0, 0.9], 2_000 * MS as i64);
        m.on_image(image(100 * MS as i64, 100 * MS)).unwrap();
        step(&mut m, 100 * MS);
        let mut out = Vec::new();
        m.on_command(
            &command(1, MotionKind::Grasp, [0.4, 0.0, 0.7], 0),
            0,
            &mut out,
        );
        m.on_goal_result(true, 300 * MS as i64, &mut out);
        assert_eq!(
            out[1],
            Action::Gripper {
                seq: 1,
                close: true
            }
        );
        out.clear();
        m.on_gripper_result(true, 400 * MS as i64, &mut out);
        m.on_image(image(410 * MS as i64, 410 * MS)).unwrap();
        let out = step(&mut m, 420 * MS);
        assert!(
            matches!(out.as_slice(), [Action::State(s)] if s.is_gripper_closed() && s.last_done_seq == 1),
            "{out:?}"
        );
    }

    #[test]
    fn silence_stale_tf_failures_and_deadlines_end_in_the_latched_safe_state() {
        let fault_of = |out: &[Action]| {
            out.iter().find_map(|a| match a {
                Action::SafeState { fault, .. } => Some(*fault),
                _ => None,
            })
        };
        // Silent camera.
        let mut m = machine([0.4, 0.0, 0.9], 5_000 * MS as i64);
        alive(&mut m, 2_000 * MS);
        assert_eq!(
            fault_of(&step(&mut m, 2_001 * MS)),
            Some(RobotFault::CameraSilent)
        );
        // Stale TF: TF ends at 1 s, the image is at 1.5 s; refused after tf_wait.
        let mut m = machine([0.4, 0.0, 0.9], 1_000 * MS as i64);
        m.on_image(image(1_500 * MS as i64, 1_500 * MS)).unwrap();
        alive(&mut m, 1_500 * MS);
        assert_eq!(step(&mut m, 1_900 * MS), []);
        // Newer images do not restart the wait.
        m.on_image(image(1_950 * MS as i64, 1_950 * MS)).unwrap();
        let out = step(&mut m, 2_001 * MS + 1);
        assert_eq!(fault_of(&out), Some(RobotFault::StaleTf));
        // A failed goal, and a goal without result by its deadline.
        for result in [Some(false), None] {
            let mut m = machine([0.4, 0.0, 0.9], 2_000 * MS as i64);
            m.on_image(image(100 * MS as i64, 100 * MS)).unwrap();
            step(&mut m, 100 * MS);
            let mut out = Vec::new();
            m.on_command(
                &command(1, MotionKind::Move, [0.5, 0.0, 0.8], 900 * MS),
                0,
                &mut out,
            );
            out.clear();
            m.on_image(image(800 * MS as i64, 800 * MS)).unwrap();
            match result {
                Some(ok) => m.on_goal_result(ok, 500 * MS as i64, &mut out),
                None => m.tick(901 * MS, &mut out),
            }
            assert_eq!(fault_of(&out), Some(RobotFault::GoalFailed), "{result:?}");
            // Latched: the next command is answered with the fault, nothing is sent.
            let mut out = Vec::new();
            m.on_command(
                &command(2, MotionKind::Move, [0.5, 0.0, 0.8], 0),
                0,
                &mut out,
            );
            assert!(
                matches!(out.as_slice(), [Action::State(s)] if s.fault == RobotFault::GoalFailed.as_u32()),
                "{out:?}"
            );
        }
    }

    #[test]
    fn a_command_taken_up_past_its_deadline_sends_no_goal() {
        // The state published at 100 ms; the command's deadline at 900 ms. Taken up at 901 ms
        // (held up on the way), it is refused, latched, and no goal goes out.
        let mut m = machine([0.4, 0.0, 0.9], 2_000 * MS as i64);
        m.on_image(image(100 * MS as i64, 100 * MS)).unwrap();
        step(&mut m, 100 * MS);
        let late = command(1, MotionKind::Move, [0.5, 0.0, 0.8], 900 * MS);
        let mut out = Vec::new();
        m.on_command(&late, 901 * MS, &mut out);
        assert!(
            !out.iter().any(|a| matches!(a, Action::Goal { .. })),
            "{out:?}"
        );
        match out.last() {
            Some(Action::SafeState { fault, reason }) => {
                assert_eq!(*fault, RobotFault::GoalFailed);
                assert!(reason.contains("past its deadline"), "{reason}");
            }
            other => panic!("{other:?}"),
        }
        // The same command in time goes out.
        let mut m = machine([0.4, 0.0, 0.9], 2_000 * MS as i64);
        m.on_image(image(100 * MS as i64, 100 * MS)).unwrap();
        step(&mut m, 100 * MS);
        let mut out = Vec::new();
        m.on_command(&late, 899 * MS, &mut out);
        assert!(
            matches!(out.as_slice(), [Action::Goal { seq: 1, .. }]),
            "{out:?}"
        );
    }

    #[test]
    fn a_command_before_the_first_state_cannot_pass_the_step_check() {
        let mut m = machine([0.4, 0.0, 0.9], 1_000 * MS as i64);
        let mut out = Vec::new();
        m.on_command(
            &command(1, MotionKind::Move, [0.5, 0.0, 0.8], 0),
            0,
            &mut out,
        );
        assert!(
            matches!(
                out.last(),
                Some(Action::SafeState {
                    fault: RobotFault::StepTooLarge,
                    ..
                })
            ),
            "{out:?}"
        );
    }

    #[test]
    fn a_contact_force_during_a_goal_ends_in_the_safe_state_measured_from_the_bias() {
        let mut m = started([0.4, 0.0, 0.9], 2_000 * MS as i64);
        // Idle: no command out, so even a large force is no contact.
        assert_eq!(push(&mut m, [0.0, 0.0, 40.0], 110 * MS), []);
        push(&mut m, [0.0; 3], 120 * MS);
        let mut out = Vec::new();
        m.on_command(
            &command(1, MotionKind::Move, [0.5, 0.0, 0.8], 0),
            0,
            &mut out,
        );
        assert!(matches!(out.as_slice(), [Action::Goal { seq: 1, .. }]));
        // 12 N, 16 N from the bias (the raw magnitude is far beyond 20 N all along): allowed.
        assert_eq!(push(&mut m, [0.0, 0.0, 12.0], 130 * MS), []);
        assert_eq!(push(&mut m, [0.0, 9.6, 12.8], 140 * MS), []);
        // 20 N exactly is still allowed.
        assert_eq!(push(&mut m, [12.0, 0.0, 16.0], 150 * MS), []);
        assert_eq!(m.status().2[6], ("peak_contact_force_n", "20.00".into()));
        let out = push(&mut m, [0.0, 15.0, 15.0], 160 * MS);
        let (fault, reason) = fault_of(&out).unwrap();
        assert_eq!(fault, RobotFault::ContactForce);
        assert_eq!(
            reason,
            "contact force 21.2 N on /wrench during the hand goal of command 1 exceeds the limit of 20.0 N"
        );
        // Latched: the result and the next command send nothing.
        let mut out = Vec::new();
        m.on_goal_result(true, 200 * MS as i64, &mut out);
        m.on_command(
            &command(2, MotionKind::Move, [0.5, 0.0, 0.8], 0),
            0,
            &mut out,
        );
        assert!(
            matches!(out.as_slice(), [Action::State(s)] if s.fault == RobotFault::ContactForce.as_u32()),
            "{out:?}"
        );
    }

    #[test]
    fn the_gripper_close_is_checked_against_the_force_at_the_grasp_pose() {
        let mut m = started([0.4, 0.0, 0.9], 2_000 * MS as i64);
        let mut out = Vec::new();
        m.on_command(
            &command(1, MotionKind::Grasp, [0.4, 0.0, 0.7], 0),
            0,
            &mut out,
        );
        // At the grasp pose the hand's weight reads differently (13.4 N from the first bias,
        // allowed); the arm is at rest there when the gripper command goes out.
        assert_eq!(push(&mut m, [6.0, 0.0, 12.0], 150 * MS), []);
        m.on_goal_result(true, 300 * MS as i64, &mut out);
        assert_eq!(fault_of(&out), None);
        // 15 N from the new bias: allowed (27.7 N from the first one would not be).
        assert_eq!(push(&mut m, [6.0, 0.0, 27.0], 310 * MS), []);
        let out = push(&mut m, [6.0, 0.0, 38.0], 320 * MS);
        let (fault, reason) = fault_of(&out).unwrap();
        assert_eq!(fault, RobotFault::ContactForce);
        assert!(
            reason.contains("26.0 N on /wrench during the gripper close of command 1"),
            "{reason}"
        );
    }

    #[test]
    fn no_state_before_the_first_joint_state_and_wrench_and_their_silence_is_a_fault() {
        // Neither ever came: the image and TF are there, but no state; after the timeout, the
        // safe state names the joint states.
        let mut m = Machine::new(settings(), 0, 0);
        m.on_tf(&tf("map", "hand_palm_link", 0, [0.4, 0.0, 0.9], DOWN), true);
        m.on_tf(
            &tf("hand_palm_link", "hand_camera_frame", 0, [0.0; 3], DOWN),
            true,
        );
        m.on_camera_info(&info()).unwrap();
        m.on_image(image(100 * MS as i64, 100 * MS)).unwrap();
        assert_eq!(step(&mut m, 200 * MS), []);
        // A joint state whose positions do not match its names is refused.
        let e = m
            .on_joint_states(&joints(&["a", "b"], &[0.1]), 300 * MS)
            .unwrap_err();
        assert_eq!(
            e.to_string(),
            "/joints: `position` has 1 values for 2 names"
        );
        m.on_image(image(900 * MS as i64, 900 * MS)).unwrap();
        let out = step(&mut m, 1_001 * MS);
        let (fault, reason) = fault_of(&out).unwrap();
        assert_eq!(fault, RobotFault::RobotSilent);
        assert_eq!(
            reason,
            "joint states silent: no usable message on /joints for 1001 ms (none since the start) \
             (last refused: /joints: `position` has 1 values for 2 names)"
        );
        assert!(!out.iter().any(|a| matches!(a, Action::Frame(_))));

        // Joint states but no wrench: still no state, then the wrench's silence.
        let mut m = Machine::new(settings(), 0, 0);
        m.on_tf(&tf("map", "hand_palm_link", 0, [0.4, 0.0, 0.9], DOWN), true);
        m.on_tf(
            &tf("hand_palm_link", "hand_camera_frame", 0, [0.0; 3], DOWN),
            true,
        );
        m.on_camera_info(&info()).unwrap();
        m.on_image(image(100 * MS as i64, 100 * MS)).unwrap();
        m.on_joint_states(&joints(&[], &[]), 100 * MS).unwrap();
        assert_eq!(step(&mut m, 200 * MS), []);
        m.on_joint_states(&joints(&[], &[]), 900 * MS).unwrap();
        m.on_image(image(900 * MS as i64, 900 * MS)).unwrap();
        let (fault, reason) = fault_of(&step(&mut m, 1_001 * MS))
            .map(|(f, r)| (f, r.to_string()))
            .unwrap();
        assert_eq!(fault, RobotFault::RobotSilent);
        assert!(
            reason.starts_with("wrist wrench silent: no usable message on /wrench"),
            "{reason}"
        );
    }

    #[test]
    fn joint_states_going_silent_during_a_goal_end_in_the_safe_state() {
        let mut m = started([0.4, 0.0, 0.9], 3_000 * MS as i64);
        let mut out = Vec::new();
        m.on_command(
            &command(1, MotionKind::Move, [0.5, 0.0, 0.8], 0),
            0,
            &mut out,
        );
        // The wrench keeps coming, the joint states stopped at 0 ms.
        for t in [500, 900] {
            push(&mut m, [0.0; 3], t * MS);
            m.on_image(image(t as i64 * MS as i64, t * MS)).unwrap();
        }
        assert_eq!(step(&mut m, 1_000 * MS), []);
        let out = step(&mut m, 1_001 * MS);
        let (fault, reason) = fault_of(&out).unwrap();
        assert_eq!(fault, RobotFault::RobotSilent);
        assert_eq!(
            reason,
            "joint states silent: no usable message on /joints for 1001 ms"
        );
    }

    #[test]
    fn the_gripper_opening_comes_from_its_joint() {
        let mut m = machine([0.4, 0.0, 0.9], 1_000 * MS as i64);
        let value = |m: &Machine| m.status().2[5].1.clone();
        assert_eq!(value(&m), "1.2000");
        // A joint state without the gripper joint keeps the last opening.
        m.on_joint_states(&joints(&["arm_lift_joint"], &[0.2]), 10 * MS)
            .unwrap();
        assert_eq!(value(&m), "1.2000");
        m.on_joint_states(&joints(&["hand_motor_joint"], &[-0.05]), 20 * MS)
            .unwrap();
        assert_eq!(value(&m), "-0.0500");
        let e = m
            .on_joint_states(&joints(&["hand_motor_joint"], &[f64::NAN]), 30 * MS)
            .unwrap_err();
        assert_eq!(e.field, "position");
        assert_eq!(value(&m), "-0.0500");
        assert_eq!(m.status().2[5].0, "gripper_opening_rad");
        assert_eq!(Machine::new(settings(), 0, 0).status().2[5].1, "unknown");
    }
}
