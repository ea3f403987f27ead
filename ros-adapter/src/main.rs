//! `ros-adapter --graph FILE`: the HSR over ROS 1 as the graph's camera and robot
//! (`ROS_MASTER_URI` names the master). On exit it prints one line on stdout: frames, goals,
//! the latency it added per cycle, and the safe state's reason.

fn main() -> std::process::ExitCode {
    dlo_graph::process::main(ros_adapter::node::NAME, |config| {
        ros_adapter::run(config).map(|summary| {
            println!("{}: exit: {summary}", ros_adapter::node::NAME);
            0
        })
    })
}
