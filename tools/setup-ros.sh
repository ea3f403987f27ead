#!/usr/bin/env bash
# Installs what the ros-adapter's tests need from Debian's packages: ROS 1 (roscore, rostopic,
# rosbag, rospy) and the Python message classes they use. Building needs none of it (the message
# definitions are vendored in ros-adapter/msg). Idempotent: nothing happens when roscore is there.
set -euo pipefail
if command -v roscore >/dev/null 2>&1; then
  echo "setup-ros: ROS 1 is installed ($(command -v roscore))"
  exit 0
fi
sudo=""
if [ "$(id -u)" -ne 0 ]; then sudo="sudo"; fi
echo "setup-ros: installing ROS 1 from Debian's packages"
$sudo apt-get update
$sudo env DEBIAN_FRONTEND=noninteractive apt-get install -y \
  ros-core python3-rospy python3-rosbag python3-rostopic python3-rosmsg \
  python3-std-msgs python3-geometry-msgs python3-sensor-msgs python3-visualization-msgs \
  python3-tf2-msgs python3-diagnostic-msgs \
  ros-std-msgs ros-geometry-msgs ros-sensor-msgs ros-visualization-msgs ros-tf2-msgs \
  ros-diagnostic-msgs
