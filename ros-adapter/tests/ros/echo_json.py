#!/usr/bin/env python3
"""echo_json.py TOPIC PACKAGE/TYPE: waits for one message on TOPIC (rospy) and prints it as JSON.

A test's eyes on ROS: the message as any ROS node receives it, every field by its ROS name.
"""

import importlib
import json
import sys

import rospy


def plain(value):
    if hasattr(value, "__slots__"):
        if hasattr(value, "to_nsec"):
            return value.to_nsec()
        return {slot: plain(getattr(value, slot)) for slot in value.__slots__}
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    if isinstance(value, bytes):
        return list(value)
    return value


def main():
    topic, kind = sys.argv[1], sys.argv[2]
    package, name = kind.split("/")
    cls = getattr(importlib.import_module(package + ".msg"), name)
    rospy.init_node("echo_json", anonymous=True, disable_signals=True)
    message = rospy.wait_for_message(topic, cls, timeout=120)
    print(json.dumps(plain(message)))


if __name__ == "__main__":
    main()
