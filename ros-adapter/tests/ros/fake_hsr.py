#!/usr/bin/env python3
"""The robot side of the ros-adapter's tests: a rospy node speaking the HSR's topics.

It publishes what the HSR publishes (a bgr8 hand-camera image with its camera_info at 30 Hz,
TF map -> odom -> base_footprint -> hand_palm_link at 100 Hz and hand_palm_link ->
hand_camera_frame on /tf_static, /hsrb/joint_states at 50 Hz, the raw wrist wrench at 100 Hz)
and answers hand goals and gripper commands as hsr_goal_bridge.py does: after 0.2 s the palm
is at the goal and the result is True; a gripper close moves hand_motor_joint from open to
closed.

The raw wrench at rest is the sensor's offset plus the hand's weight, 25 N in all (more than
the adapter's contact limit: only a change counts as contact).

Every goal and gripper command received is printed to stdout as one JSON line, so the test
sees exactly what reached ROS. Lines on stdin change its behaviour: `stop_camera`,
`stop_tf`, `stop_joints`, `fail_goals`, `contact_on_goal N`: a hand goal meets the
table, the wrench's force grows by N newtons along z and the goal is never answered, and
`table_at Z`: a table whose top is at z = Z in map, which pushes on fingertips 83 mm below the
palm with 2000 N/m once a goal has put them below it (the simulator's contact stiffness). It
prints `ready` once its publishers and subscribers exist.

With `--late-goals` it publishes the goal results from the start but subscribes to the hand
goals only when told `serve_goals`: a goal server whose connection comes after another
listener's.
"""

import json
import sys
import threading

import rospy
from geometry_msgs.msg import PoseStamped, TransformStamped, WrenchStamped
from sensor_msgs.msg import CameraInfo, Image, JointState
from std_msgs.msg import Bool
from tf2_msgs.msg import TFMessage

WIDTH, HEIGHT = 64, 48
# The palm's start pose in map (pointing down: a half turn about x) and the camera's mounting.
START = [0.4, 0.0, 0.9], [1.0, 0.0, 0.0, 0.0]
MOUNT = [0.0, 0.03, 0.05], [0.0, 0.0, 0.7071067811865476, 0.7071067811865476]
K = [50.0, 0.0, 31.5, 0.0, 51.0, 23.5, 0.0, 0.0, 1.0]
D = [0.01, -0.02, 0.001, 0.002, 0.003]
# The fingertips below the palm along its z axis (m; the palm points down).
FINGERTIPS = 0.083
# The raw wrist force at rest (N): offset and the hand's weight, |.| = 25 N.
AT_REST = [4.0, -3.0, -24.0]
JOINTS = ["arm_lift_joint", "arm_flex_joint", "arm_roll_joint", "wrist_flex_joint",
          "wrist_roll_joint", "hand_motor_joint", "head_pan_joint", "head_tilt_joint"]
ARM = [0.2, -0.5, 0.0, -1.07, 0.0]
HAND_OPEN, HAND_CLOSED = 1.2, -0.05


def pixels():
    """The image's bytes: byte i of the bgr8 image is (7 i) mod 251."""
    return bytes((7 * i) % 251 for i in range(WIDTH * HEIGHT * 3))


def transform(parent, child, stamp, t, q):
    m = TransformStamped()
    m.header.frame_id, m.header.stamp, m.child_frame_id = parent, stamp, child
    m.transform.translation.x, m.transform.translation.y, m.transform.translation.z = t
    r = m.transform.rotation
    r.x, r.y, r.z, r.w = q
    return m


def say(**kw):
    sys.stdout.write(json.dumps(kw) + "\n")
    sys.stdout.flush()


def main():
    rospy.init_node("fake_hsr", disable_signals=True)
    state = {"camera": True, "tf": True, "joints": True, "fail": False, "palm": START,
             "hand": HAND_OPEN, "contact": None, "push": 0.0, "table": None}
    lock = threading.Lock()
    image_pub = rospy.Publisher("/hsrb/hand_camera/image_raw", Image, queue_size=2)
    info_pub = rospy.Publisher("/hsrb/hand_camera/camera_info", CameraInfo, queue_size=2)
    tf_pub = rospy.Publisher("/tf", TFMessage, queue_size=10)
    static_pub = rospy.Publisher("/tf_static", TFMessage, queue_size=1, latch=True)
    goal_result = rospy.Publisher("/dlograsp/hand_goal/result", Bool, queue_size=4)
    gripper_result = rospy.Publisher("/dlograsp/gripper/result", Bool, queue_size=4)
    joints_pub = rospy.Publisher("/hsrb/joint_states", JointState, queue_size=10)
    wrench_pub = rospy.Publisher("/hsrb/wrist_wrench/raw", WrenchStamped, queue_size=10)
    static_pub.publish(TFMessage([transform("hand_palm_link", "hand_camera_frame", rospy.Time(0), *MOUNT)]))

    def on_goal(m):
        p, q = m.pose.position, m.pose.orientation
        pose = [p.x, p.y, p.z], [q.x, q.y, q.z, q.w]
        say(goal={"frame": m.header.frame_id, "t": pose[0], "q": pose[1]})
        with lock:
            contact = state["contact"]
        if contact is not None:
            rospy.sleep(0.05)
            with lock:
                state["push"] = contact
            return
        rospy.sleep(0.2)
        with lock:
            ok = not state["fail"]
            if ok:
                state["palm"] = pose
                if state["table"] is not None:
                    tips = pose[0][2] - FINGERTIPS
                    state["push"] = 2000.0 * max(0.0, state["table"] - tips)
        goal_result.publish(Bool(data=ok))

    def on_gripper(m):
        say(gripper={"close": m.data})
        with lock:
            state["hand"] = HAND_CLOSED if m.data else HAND_OPEN
        rospy.sleep(0.1)
        gripper_result.publish(Bool(data=True))

    goal_subscribers = []

    def serve_goals():
        goal_subscribers.append(rospy.Subscriber("/dlograsp/hand_goal", PoseStamped, on_goal))

    if "--late-goals" not in sys.argv[1:]:
        serve_goals()
    rospy.Subscriber("/dlograsp/gripper", Bool, on_gripper)

    def commands():
        for line in sys.stdin:
            word = line.strip()
            with lock:
                if word == "stop_camera":
                    state["camera"] = False
                elif word == "stop_tf":
                    state["tf"] = False
                elif word == "stop_joints":
                    state["joints"] = False
                elif word == "fail_goals":
                    state["fail"] = True
                elif word.startswith("contact_on_goal "):
                    state["contact"] = float(word.split()[1])
                elif word.startswith("table_at "):
                    state["table"] = float(word.split()[1])
                elif word == "serve_goals" and not goal_subscribers:
                    serve_goals()
            say(done=word)

    threading.Thread(target=commands, daemon=True).start()
    data = pixels()
    say(ready=True)
    rate = rospy.Rate(100)
    tick = 0
    while not rospy.is_shutdown():
        now = rospy.Time.now()
        with lock:
            camera, tf, palm = state["camera"], state["tf"], state["palm"]
            joints, hand, push = state["joints"], state["hand"], state["push"]
        if tf:
            tf_pub.publish(TFMessage([
                transform("map", "odom", now, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]),
                transform("odom", "base_footprint", now, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]),
                transform("base_footprint", "hand_palm_link", now, *palm),
            ]))
        wrench = WrenchStamped()
        wrench.header.stamp, wrench.header.frame_id = now, "wrist_wrench_frame"
        f = wrench.wrench.force
        f.x, f.y, f.z = AT_REST[0], AT_REST[1], AT_REST[2] + push
        wrench_pub.publish(wrench)
        if joints and tick % 2 == 0:
            js = JointState(name=JOINTS, position=ARM + [hand, 0.0, 0.0])
            js.header.stamp = now
            joints_pub.publish(js)
        if camera and tick % 3 == 0:
            info = CameraInfo(width=WIDTH, height=HEIGHT, distortion_model="plumb_bob", D=D, K=K)
            info.header.stamp, info.header.frame_id = now, "hand_camera_frame"
            info_pub.publish(info)
            image = Image(height=HEIGHT, width=WIDTH, encoding="bgr8", step=WIDTH * 3, data=data)
            image.header.stamp, image.header.frame_id = now, "hand_camera_frame"
            image_pub.publish(image)
        tick += 1
        rate.sleep()


if __name__ == "__main__":
    main()
