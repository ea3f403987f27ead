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
    /// The adapter's status (`diagnostic_msgs/DiagnosticArray`).
    pub status_topic: String,
    /// The world frame.
    pub map_frame: String,
    /// The frame hand goals are for.
    pub palm_frame: String,
    /// The hand camera's optical frame.
    pub camera_frame: String,
    /// The oldest TF sample an interpolation may use, from the image stamp (ms).
    pub max_tf_age_ms: u64,
    /// How long to wait for TF to reach an image's stamp before it is stale (ms).
    pub tf_wait_ms: u64,
    /// The camera is silent after this long without an image (ms).
    pub camera_timeout_ms: u64,
    /// The farthest the palm may be sent in one goal (m).
    pub max_step_m: f64,
}

impl Default for RosSection {
    /// The HSR's names and the bridge's topics.
    fn default() -> Self {
        RosSection {
            node_name: "dlograsp_ros_adapter".into(),
            image_topic: "/hsrb/hand_camera/image_raw".into(),
            camera_info_topic: "/hsrb/hand_camera/camera_info".into(),
            runstop_topic: "/hsrb/runstop_button".into(),
            hand_goal_topic: "/dlograsp/hand_goal".into(),
            hand_goal_result_topic: "/dlograsp/hand_goal/result".into(),
            gripper_topic: "/dlograsp/gripper".into(),
            gripper_result_topic: "/dlograsp/gripper/result".into(),
            markers_topic: "/dlograsp/markers".into(),
            grasp_pose_topic: "/dlograsp/grasp_pose".into(),
            status_topic: "/dlograsp/status".into(),
            map_frame: "map".into(),
            palm_frame: "hand_palm_link".into(),
            camera_frame: "hand_camera_frame".into(),
            max_tf_age_ms: 200,
            tf_wait_ms: 500,
            camera_timeout_ms: 2_000,
            max_step_m: 0.5,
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
            ("ros.hand_goal_topic", &self.hand_goal_topic),
            ("ros.hand_goal_result_topic", &self.hand_goal_result_topic),
            ("ros.gripper_topic", &self.gripper_topic),
            ("ros.gripper_result_topic", &self.gripper_result_topic),
            ("ros.markers_topic", &self.markers_topic),
            ("ros.grasp_pose_topic", &self.grasp_pose_topic),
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
        ] {
            if v == 0 {
                return Some((key, "must be > 0".into()));
            }
        }
        if !(self.max_step_m.is_finite() && self.max_step_m > 0.0) {
            return Some((
                "ros.max_step_m",
                "must be a positive number of metres".into(),
            ));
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
    }
}
