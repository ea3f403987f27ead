//! `ros-adapter --graph FILE`: the HSR over ROS 1 as the graph's camera and robot
//! (`ROS_MASTER_URI` names the master).

fn main() -> std::process::ExitCode {
    dlo_graph::process::main(ros_adapter::node::NAME, |config| {
        ros_adapter::run(config).map(|_| 0)
    })
}
