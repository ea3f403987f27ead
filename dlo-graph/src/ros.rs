//! `[ros]`: the ros-adapter's topic and frame names and its own safety limits.
//!
//! Every key is optional; the defaults are the Toyota HSR's names (its ROS interface manual)
//! and the topics of the goal bridge (`ros-adapter/bridge/hsr_goal_bridge.py`). Unknown keys
//! are errors, like everywhere in the graph file.

use serde::{Deserialize, Serialize};

/// `[ros]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RosSection {
    /// The ROS node name of the ros-adapter.
    pub node_name: String,
    /// The hand camera's image (`sensor_msgs/Image`, `rgb8` or `bgr8`).
    pub image_topic: String,
    /// The hand camera's `sensor_msgs/CameraInfo` (`D`, `K`).
    pub camera_info_topic: String,
    /// The run-stop (`std_msgs/Bool`, `true` while pressed).
    pub runstop_topic: String,
    /// The robot's joint states (`sensor_msgs/JointState`): the driver is alive while they
    /// come, and the gripper's opening is read from them.
    pub joint_states_topic: String,
    /// The wrist force-torque sensor (`geometry_msgs/WrenchStamped`, uncompensated), for
    /// contact sensing.
    pub wrench_topic: String,
    /// Hand goals out (`geometry_msgs/PoseStamped` of the palm frame in the map frame).
    pub hand_goal_topic: String,
    /// The result of each hand goal (`std_msgs/Bool`, `true`: reached).
    pub hand_goal_result_topic: String,
    /// Gripper commands out (`std_msgs/Bool`, `true`: close with the bridge's force,
    /// `false`: open).
    pub gripper_topic: String,
    /// The result of each gripper command (`std_msgs/Bool`, `true`: done).
    pub gripper_result_topic: String,
    /// RViz: the current spline and its control points (`visualization_msgs/MarkerArray`).
    pub markers_topic: String,
    /// RViz: the grasp pose (`geometry_msgs/PoseStamped`).
    pub grasp_pose_topic: String,
    /// RViz: the camera pose of every view sent into the graph (`geometry_msgs/PoseArray` in
    /// the map frame, latched, republished after each view).
    pub view_poses_topic: String,
    /// The adapter's status (`diagnostic_msgs/DiagnosticArray`).
    pub status_topic: String,
    /// The world frame.
    pub map_frame: String,
    /// The frame hand goals are for.
    pub palm_frame: String,
    /// The hand camera's optical frame.
    pub camera_frame: String,
    /// The joint whose position is the gripper's opening (rad), reported in the status.
    pub gripper_joint: String,
    /// The oldest TF sample an interpolation may use, from the image stamp (ms).
    pub max_tf_age_ms: u64,
    /// How long to wait for TF to reach an image's stamp before it is stale (ms).
    pub tf_wait_ms: u64,
    /// The camera is silent after this long without an image (ms).
    pub camera_timeout_ms: u64,
    /// The robot's driver is silent after this long without joint states (ms). Counted from
    /// the start too: the first state waits for the first joint state.
    pub joint_states_timeout_ms: u64,
    /// The wrist sensor is silent after this long without a wrench (ms); as for joint states.
    pub wrench_timeout_ms: u64,
    /// The largest contact force (N) allowed while a hand goal or gripper command is out: the
    /// magnitude of the wrist force less its reading before the command.
    pub max_contact_force_n: f64,
    /// The farthest the palm may be sent in one goal (m).
    pub max_step_m: f64,
    /// The contact-guarded grasp on ROS (when the method has `[grasp.descent]`): the palm goes
    /// down in hand goals of this length, the wrist force read at rest after each (m). A
    /// contact is found within one step, so this bounds how far past it the fingertips press.
    pub descent_step_m: f64,
    /// Wrist wrench samples averaged at rest for the descent's tare and after each step.
    pub descent_samples: u32,
}

impl Default for RosSection {
    /// The HSR's names and the bridge's topics.
    fn default() -> Self {
        RosSection {
            node_name: "dlograsp_ros_adapter".into(),
            image_topic: "/hsrb/hand_camera/image_raw".into(),
            camera_info_topic: "/hsrb/hand_camera/camera_info".into(),
            runstop_topic: "/hsrb/runstop_button".into(),
            joint_states_topic: "/hsrb/joint_states".into(),
            wrench_topic: "/hsrb/wrist_wrench/raw".into(),
            hand_goal_topic: "/dlograsp/hand_goal".into(),
            hand_goal_result_topic: "/dlograsp/hand_goal/result".into(),
            gripper_topic: "/dlograsp/gripper".into(),
            gripper_result_topic: "/dlograsp/gripper/result".into(),
            markers_topic: "/dlograsp/markers".into(),
            grasp_pose_topic: "/dlograsp/grasp_pose".into(),
            view_poses_topic: "/dlograsp/view_poses".into(),
            status_topic: "/dlograsp/status".into(),
            map_frame: "map".into(),
            palm_frame: "hand_palm_link".into(),
            camera_frame: "hand_camera_frame".into(),
            gripper_joint: "hand_motor_joint".into(),
            max_tf_age_ms: 200,
            tf_wait_ms: 500,
            camera_timeout_ms: 2_000,
            // The HSR publishes both at about 100 Hz: a second of silence is a dead driver,
            // not jitter.
            joint_states_timeout_ms: 1_000,
            wrench_timeout_ms: 1_000,
            // Above the arm's rated payload (1.2 kg, 11.8 N, which a held cable never nears)
            // plus the sensor's drift and the hand's inertial forces during a slow move (a
            // few N); a light contact with the table reaches it long before the arm could
            // press hard.
            max_contact_force_n: 20.0,
            max_step_m: 0.5,
            // 3 mm past the contact press with 6 N at the model's 2000 N/m (hsr_sim::contact),
            // within the gripper's give; at 100 Hz, three samples are 30 ms a step.
            descent_step_m: 0.003,
            descent_samples: 3,
        }
    }
}

impl RosSection {
    /// Whether every value is the default (then the section is not written).
    pub fn is_default(&self) -> bool {
        *self == RosSection::default()
    }

    /// The first invalid key and why: names must be non-empty without spaces, topics
    /// absolute, durations and the step limit positive.
    pub fn invalid(&self) -> Option<(&'static str, String)> {
        let topics = [
            ("ros.image_topic", &self.image_topic),
            ("ros.camera_info_topic", &self.camera_info_topic),
            ("ros.runstop_topic", &self.runstop_topic),
            ("ros.joint_states_topic", &self.joint_states_topic),
            ("ros.wrench_topic", &self.wrench_topic),
            ("ros.hand_goal_topic", &self.hand_goal_topic),
            ("ros.hand_goal_result_topic", &self.hand_goal_result_topic),
            ("ros.gripper_topic", &self.gripper_topic),
            ("ros.gripper_result_topic", &self.gripper_result_topic),
            ("ros.markers_topic", &self.markers_topic),
            ("ros.grasp_pose_topic", &self.grasp_pose_topic),
            ("ros.view_poses_topic", &self.view_poses_topic),
            ("ros.status_topic", &self.status_topic),
        ];
        for (key, topic) in topics {
            if !topic.starts_with('/') || topic.len() < 2 || topic.contains(char::is_whitespace) {
                return Some((key, format!("`{topic}` must be an absolute topic name")));
            }
        }
        for (key, name) in [
            ("ros.node_name", &self.node_name),
            ("ros.map_frame", &self.map_frame),
            ("ros.palm_frame", &self.palm_frame),
            ("ros.camera_frame", &self.camera_frame),
            ("ros.gripper_joint", &self.gripper_joint),
        ] {
            if name.is_empty() || name.contains(char::is_whitespace) || name.contains('/') {
                return Some((
                    key,
                    format!("`{name}` must be a name without `/` or spaces"),
                ));
            }
        }
        for (key, v) in [
            ("ros.max_tf_age_ms", self.max_tf_age_ms),
            ("ros.tf_wait_ms", self.tf_wait_ms),
            ("ros.camera_timeout_ms", self.camera_timeout_ms),
            ("ros.joint_states_timeout_ms", self.joint_states_timeout_ms),
            ("ros.wrench_timeout_ms", self.wrench_timeout_ms),
        ] {
            if !(1..=crate::config::MAX_DURATION_MS).contains(&v) {
                return Some((
                    key,
                    format!(
                        "is {v}: must be 1 to {} ms (a day)",
                        crate::config::MAX_DURATION_MS
                    ),
                ));
            }
        }
        if !(self.max_step_m.is_finite() && self.max_step_m > 0.0) {
            return Some((
                "ros.max_step_m",
                "must be a positive number of metres".into(),
            ));
        }
        if !(self.max_contact_force_n.is_finite() && self.max_contact_force_n > 0.0) {
            return Some((
                "ros.max_contact_force_n",
                "must be a positive number of newtons".into(),
            ));
        }
        if !(self.descent_step_m.is_finite()
            && self.descent_step_m > 0.0
            && self.descent_step_m <= 0.02)
        {
            return Some(("ros.descent_step_m", "must be in (0, 0.02] m".into()));
        }
        if !(1..=100).contains(&self.descent_samples) {
            return Some(("ros.descent_samples", "must be 1 to 100".into()));
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_defaults_are_the_hsrs_names_and_valid() {
        let ros = RosSection::default();
        assert_eq!(ros.image_topic, "/hsrb/hand_camera/image_raw");
        assert_eq!(ros.runstop_topic, "/hsrb/runstop_button");
        assert_eq!(ros.joint_states_topic, "/hsrb/joint_states");
        assert_eq!(ros.wrench_topic, "/hsrb/wrist_wrench/raw");
        assert_eq!(ros.gripper_joint, "hand_motor_joint");
        assert_eq!(
            (ros.map_frame.as_str(), ros.palm_frame.as_str()),
            ("map", "hand_palm_link")
        );
        assert_eq!(ros.invalid(), None);
        assert!(ros.is_default());
    }

    #[test]
    fn a_partial_section_keeps_the_other_defaults_and_bad_values_are_named() {
        let ros: RosSection = toml::from_str("image_topic = \"/cam/image\"").unwrap();
        assert_eq!(ros.image_topic, "/cam/image");
        assert_eq!(ros.status_topic, "/dlograsp/status");
        assert!(toml::from_str::<RosSection>("imgae_topic = \"/x\"").is_err());
        let bad = RosSection {
            hand_goal_topic: "hand_goal".into(),
            ..Default::default()
        };
        assert_eq!(bad.invalid().unwrap().0, "ros.hand_goal_topic");
        let bad = RosSection {
            max_step_m: 0.0,
            ..Default::default()
        };
        assert_eq!(bad.invalid().unwrap().0, "ros.max_step_m");
        let bad = RosSection {
            camera_frame: "/hand camera".into(),
            ..Default::default()
        };
        assert_eq!(bad.invalid().unwrap().0, "ros.camera_frame");
        let bad = RosSection {
            tf_wait_ms: 0,
            ..Default::default()
        };
        assert_eq!(bad.invalid().unwrap().0, "ros.tf_wait_ms");
        let bad = RosSection {
            max_contact_force_n: f64::NAN,
            ..Default::default()
        };
        assert_eq!(bad.invalid().unwrap().0, "ros.max_contact_force_n");
        let bad = RosSection {
            joint_states_timeout_ms: 0,
            ..Default::default()
        };
        assert_eq!(bad.invalid().unwrap().0, "ros.joint_states_timeout_ms");
    }
}
