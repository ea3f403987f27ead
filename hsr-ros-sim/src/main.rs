//! `hsr-ros-sim --graph FILE`: the simulated HSR on the HSR's ROS topics
//! (`ROS_MASTER_URI` names the master).

fn main() -> std::process::ExitCode {
    dlo_graph::process::main(hsr_ros_sim::NAME, |config| {
        hsr_ros_sim::run(config).map(|s| {
            eprintln!(
                "{}: {} images, {} goals ({} refused or abandoned), gripper verdict {:?}",
                hsr_ros_sim::NAME,
                s.images,
                s.goals,
                s.goals_failed,
                s.grasp_code
            );
            0
        })
    })
}
