#!/usr/bin/env bash
# Installs what the ROS tests need from Debian's packages: ROS 1 (roscore, rostopic, rosbag,
# rospy), the Python message classes they use, and Pillow (dlograsp's bag writer reads the
# capture's PNGs with it). Building needs none of it (the message definitions are vendored in
# ros-adapter/msg). Idempotent: nothing happens when every package is installed.
set -euo pipefail
packages=(
  ros-core python3-rospy python3-rosbag python3-rostopic python3-rosmsg
  python3-std-msgs python3-geometry-msgs python3-sensor-msgs python3-visualization-msgs
  python3-tf2-msgs python3-diagnostic-msgs
  ros-std-msgs ros-geometry-msgs ros-sensor-msgs ros-visualization-msgs ros-tf2-msgs
  ros-diagnostic-msgs python3-pil
)
missing=()
for p in "${packages[@]}"; do
  dpkg -s "$p" >/dev/null 2>&1 || missing+=("$p")
done
if [ ${#missing[@]} -eq 0 ]; then
  echo "setup-ros: ROS 1 and its Python packages are installed ($(command -v roscore))"
  exit 0
fi
sudo=""
if [ "$(id -u)" -ne 0 ]; then sudo="sudo"; fi
echo "setup-ros: installing from Debian's packages: ${missing[*]}"
$sudo apt-get update
$sudo env DEBIAN_FRONTEND=noninteractive apt-get install -y "${missing[@]}"
