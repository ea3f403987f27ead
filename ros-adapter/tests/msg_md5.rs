//! The MD5 sum rosrust computes for every vendored message equals real ROS's: the one of the
//! message's class in ROS's Python packages (Debian's `python3-*-msgs`), which is what a ROS
//! node compares when a publisher and a subscriber connect.

mod support;

#[test]
fn every_vendored_message_has_the_md5_sum_of_real_ros() {
    let ours = ros_adapter::msg::md5sums();
    let program = ours
        .iter()
        .map(|(name, _)| {
            let (package, class) = name.split_once('/').unwrap();
            format!("from {package}.msg import {class}; print('{name}', {class}._md5sum)")
        })
        .collect::<Vec<_>>()
        .join("\n");
    let out = std::process::Command::new(support::PYTHON)
        .args(["-c", &program])
        .output()
        .expect("the system python3 runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let theirs = String::from_utf8(out.stdout).unwrap();
    let theirs: Vec<(&str, &str)> = theirs.lines().map(|l| l.split_once(' ').unwrap()).collect();
    assert_eq!(theirs.len(), ours.len());
    for ((name, md5), (their_name, their_md5)) in ours.iter().zip(&theirs) {
        assert_eq!(name, their_name);
        assert_eq!(md5, their_md5, "{name}");
    }
}

#[test]
fn the_vendored_definitions_are_the_ones_rosmsg_shows() {
    // `rosmsg md5` computes the sum from the .msg files of the installed ROS packages.
    let out = std::process::Command::new("rosmsg")
        .args(["md5", "sensor_msgs/CameraInfo"])
        .output()
        .expect("rosmsg runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let theirs = String::from_utf8(out.stdout).unwrap();
    let ours = ros_adapter::msg::md5sums()
        .into_iter()
        .find(|(n, _)| *n == "sensor_msgs/CameraInfo")
        .unwrap()
        .1;
    assert_eq!(theirs.trim(), ours);
}
