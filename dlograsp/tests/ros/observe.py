#!/usr/bin/env python3
"""observe.py [--press-on-goal N PRESS_TOPIC] TOPIC TYPE [TOPIC TYPE ...]: prints every
message of the topics as JSON lines.

A test's eyes on ROS during a whole run: each line is {"topic": ..., "msg": {...}} with every
field by its ROS name, as any rospy node receives it. With --press-on-goal it also presses the
simulated run-stop (std_msgs/Bool true on PRESS_TOPIC) the moment the N-th hand goal arrives,
while that goal is under way. It prints `ready` once subscribed and runs until terminated.
"""

import importlib
import json
import os
import sys
import threading

import rospy

# Every field by its ROS name, as the ros-adapter's tests print one message.
sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "../../../ros-adapter/tests/ros"))
from echo_json import plain  # noqa: E402
from std_msgs.msg import Bool

GOAL_TOPIC = "/dlograsp/hand_goal"


def main():
    pairs = sys.argv[1:]
    press_on, press = None, None
    if pairs[:1] == ["--press-on-goal"]:
        press_on, press_topic, pairs = int(pairs[1]), pairs[2], pairs[3:]
    rospy.init_node("observe", anonymous=True, disable_signals=True)
    if press_on is not None:
        press = rospy.Publisher(press_topic, Bool, queue_size=1, latch=True)
    lock = threading.Lock()
    goals = [0]

    def printer(topic):
        def on_message(message):
            line = json.dumps({"topic": topic, "msg": plain(message)})
            with lock:
                if topic == GOAL_TOPIC:
                    goals[0] += 1
                    if goals[0] == press_on:
                        press.publish(Bool(data=True))
                        sys.stdout.write("pressed\n")
                sys.stdout.write(line + "\n")
                sys.stdout.flush()
        return on_message

    subscribers = []
    for topic, kind in zip(pairs[0::2], pairs[1::2]):
        package, name = kind.split("/")
        cls = getattr(importlib.import_module(package + ".msg"), name)
        subscribers.append(rospy.Subscriber(topic, cls, printer(topic)))
    with lock:
        sys.stdout.write("ready\n")
        sys.stdout.flush()
    rospy.spin()


if __name__ == "__main__":
    main()
