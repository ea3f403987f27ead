#!/usr/bin/env python3
"""The robot side of the ros-adapter's tests: a rospy node speaking the HSR's topics.

It publishes what the HSR publishes (a bgr8 hand-camera image with its camera_info at 30 Hz,
TF map -> odom -> base_footprint -> hand_palm_link at 100 Hz and hand_palm_link ->
hand_camera_frame on /tf_static) and answers hand goals and gripper commands as
hsr_goal_bridge.py does: after 0.2 s the palm is at the goal and the result is True.

Every goal and gripper command received is printed to stdout as one JSON line, so the test
sees exactly what reached ROS. Lines on stdin change its behaviour: `stop_camera`,
`stop_tf`, `fail_goals`. It prints `ready` once its publishers and subscribers exist.
"""

import json
import sys
import threading

import rospy
from geometry_msgs.msg import PoseStamped, TransformStamped
from sensor_msgs.msg import CameraInfo, Image
from std_msgs.msg import Bool
from tf2_msgs.msg import TFMessage

WIDTH, HEIGHT = 64, 48
# The palm's start pose in map (pointing down: a half turn about x) and the camera's mounting.
START = [0.4, 0.0, 0.9], [1.0, 0.0, 0.0, 0.0]
MOUNT = [0.0, 0.03, 0.05], [0.0, 0.0, 0.7071067811865476, 0.7071067811865476]
K = [50.0, 0.0, 31.5, 0.0, 51.0, 23.5, 0.0, 0.0, 1.0]
D = [0.01, -0.02, 0.001, 0.002, 0.003]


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
    state = {"camera": True, "tf": True, "fail": False, "palm": START}
    lock = threading.Lock()
    image_pub = rospy.Publisher("/hsrb/hand_camera/image_raw", Image, queue_size=2)
    info_pub = rospy.Publisher("/hsrb/hand_camera/camera_info", CameraInfo, queue_size=2)
    tf_pub = rospy.Publisher("/tf", TFMessage, queue_size=10)
    static_pub = rospy.Publisher("/tf_static", TFMessage, queue_size=1, latch=True)
    goal_result = rospy.Publisher("/dlograsp/hand_goal/result", Bool, queue_size=4)
    gripper_result = rospy.Publisher("/dlograsp/gripper/result", Bool, queue_size=4)
    static_pub.publish(TFMessage([transform("hand_palm_link", "hand_camera_frame", rospy.Time(0), *MOUNT)]))

    def on_goal(m):
        p, q = m.pose.position, m.pose.orientation
        pose = [p.x, p.y, p.z], [q.x, q.y, q.z, q.w]
        say(goal={"frame": m.header.frame_id, "t": pose[0], "q": pose[1]})
        rospy.sleep(0.2)
        with lock:
            ok = not state["fail"]
            if ok:
                state["palm"] = pose
        goal_result.publish(Bool(data=ok))

    def on_gripper(m):
        say(gripper={"close": m.data})
        rospy.sleep(0.1)
        gripper_result.publish(Bool(data=True))

    rospy.Subscriber("/dlograsp/hand_goal", PoseStamped, on_goal)
    rospy.Subscriber("/dlograsp/gripper", Bool, on_gripper)

    def commands():
        for line in sys.stdin:
            word = line.strip()
            with lock:
                if word == "stop_camera":
                    state["camera"] = False
                elif word == "stop_tf":
                    state["tf"] = False
                elif word == "fail_goals":
                    state["fail"] = True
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
        if tf:
            tf_pub.publish(TFMessage([
                transform("map", "odom", now, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]),
                transform("odom", "base_footprint", now, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]),
                transform("base_footprint", "hand_palm_link", now, *palm),
            ]))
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
