#!/usr/bin/env python3
"""hsr_goal_bridge: carries out the ros-adapter's hand goals and gripper commands on the HSR.

Runs on the robot (or any machine of its ROS network) beside Toyota's software, in Python 3
with rospy and `hsrb_interface` (ROS Noetic on the HSR's PC). Everything the Rust side sends is
a standard ROS message; this bridge is the only code that knows Toyota's interface.

Topics (the defaults of the graph file's `[ros]` section; remap them like any rospy node's):

  in   /dlograsp/hand_goal           geometry_msgs/PoseStamped  hand_palm_link target, any frame
                                                                 TF knows (the adapter sends map)
  out  /dlograsp/hand_goal/result    std_msgs/Bool              True: reached, False: failed
  in   /dlograsp/gripper             std_msgs/Bool              True: close with ~grasp_force_n,
                                                                 False: open
  out  /dlograsp/gripper/result      std_msgs/Bool              True: done, False: failed

A hand goal goes to `whole_body.move_end_effector_pose(pose, ref_frame_id)` (the
`/plan_with_hand_goals` planner and the whole-body controller), a close to
`gripper.apply_force(~grasp_force_n)`, an open to `gripper.command(~open_angle_rad)`. Each
call blocks until the motion ends; commands are carried out one at a time, in order, and each
gets exactly one result. The adapter sends the next command only after the result of the
previous one, and refuses unsafe goals before they reach this bridge; the run-stop stops the
robot in hardware whatever this bridge does.

Parameters (private): ~grasp_force_n (default 0.8, N), ~open_angle_rad (default 1.2).

Run:  python3 hsr_goal_bridge.py   (ROS_MASTER_URI naming the HSR's master)
"""

import queue
import threading

import rospy
from geometry_msgs.msg import PoseStamped
from std_msgs.msg import Bool

import hsrb_interface
from hsrb_interface import geometry


def palm_pose(msg):
    """The hsrb_interface pose of a PoseStamped (position and quaternion unchanged)."""
    p, q = msg.pose.position, msg.pose.orientation
    return geometry.Pose(geometry.Vector3(p.x, p.y, p.z), geometry.Quaternion(q.x, q.y, q.z, q.w))


def main():
    # hsrb_interface.Robot() initialises the rospy node itself.
    robot = hsrb_interface.Robot()
    whole_body = robot.get("whole_body")
    gripper = robot.get("gripper")
    force = rospy.get_param("~grasp_force_n", 0.8)
    open_angle = rospy.get_param("~open_angle_rad", 1.2)
    goal_result = rospy.Publisher("/dlograsp/hand_goal/result", Bool, queue_size=4)
    gripper_result = rospy.Publisher("/dlograsp/gripper/result", Bool, queue_size=4)
    work = queue.Queue(maxsize=8)

    def worker():
        while not rospy.is_shutdown():
            try:
                kind, msg = work.get(timeout=0.5)
            except queue.Empty:
                continue
            ok = False
            try:
                if kind == "goal":
                    whole_body.move_end_effector_pose(palm_pose(msg), ref_frame_id=msg.header.frame_id)
                elif msg.data:
                    gripper.apply_force(force)
                else:
                    gripper.command(open_angle)
                ok = True
            except Exception as e:  # hsrb_interface raises its own exceptions for every failure
                rospy.logerr("hsr_goal_bridge: %s failed: %s", kind, e)
            (goal_result if kind == "goal" else gripper_result).publish(Bool(data=ok))

    threading.Thread(target=worker, name="hsr_goal_bridge", daemon=True).start()
    rospy.Subscriber("/dlograsp/hand_goal", PoseStamped, lambda m: work.put(("goal", m)))
    rospy.Subscriber("/dlograsp/gripper", Bool, lambda m: work.put(("gripper", m)))
    rospy.loginfo("hsr_goal_bridge: ready")
    rospy.spin()


if __name__ == "__main__":
    main()
