//! The ros-adapter: the Toyota HSR on ROS 1 as the camera and the robot of the process graph.
//!
//! It is a rosrust node and an iceoryx2 node at once. From ROS it takes the hand camera
//! (`image_raw`, `camera_info`), TF (`/tf`, `/tf_static`), the run-stop, the joint states and
//! the wrist wrench; into the graph it publishes the camera frames (RGB8, the capture instant's
//! `map → camera` pose from TF, the intrinsics from `camera_info`) and the robot states, as
//! `camera-capture` and `sim-robot` do in simulation. The rt-loop's motion commands go out to
//! ROS as `geometry_msgs/PoseStamped` hand goals of `hand_palm_link` in `map` and
//! `std_msgs/Bool` gripper commands, whose results come back as `std_msgs/Bool`;
//! `bridge/hsr_goal_bridge.py` carries them out on the HSR with Toyota's `hsrb_interface`. The
//! spline, its control points, the grasp pose and the views' camera poses go to RViz, the
//! status to `diagnostic_msgs/DiagnosticArray`. Every topic and frame name is in the graph
//! file's `[ros]` section.
//!
//! Its safety does not rely on the rt-loop: a goal outside the workspace box or beyond the step
//! limit is never published, and a run-stop, a silent camera, stale TF, a failed goal, silent
//! joint states or wrench, or a contact force beyond the limit end in the safe state with the
//! reason.
//!
//! | module | what |
//! |---|---|
//! | [`msg`] | the ROS message types, generated from the vendored definitions |
//! | [`tf`] | a TF buffer: chains, interpolation, no extrapolation, a maximum age |
//! | [`safety`] | the goal checks |
//! | [`convert`] | ROS messages ↔ the graph's payloads, RViz markers, the status |
//! | [`machine`] | the protocol as a state machine without I/O |
//! | [`latency`] | the latency the adapter adds per cycle |
//! | [`node`] | the process: the machine wired to rosrust and iceoryx2 |
//! | [`roscore`] | the master of a run: the one that answers, or a `roscore` started and stopped with it |
//! | [`ros_node`] | joining the master, advertising, subscribing into a channel (shared with `hsr-ros-sim`) |
#![warn(missing_docs)]

pub mod convert;
pub mod latency;
pub mod machine;
pub mod msg;
pub mod node;
pub mod ros_node;
pub mod roscore;
pub mod safety;
pub mod tf;

pub use node::{run, AdapterError, Summary};
