#!/usr/bin/python3
"""Writes a ROS 1 bag, as `rosbag record` would have on the HSR, from a capture folder.

    write_bag.py CAPTURE OUT.bag [--compression none|bz2|lz4] [--encoding rgb8|bgr8] ...

The robot looks and moves: it rests ~1 s at each of the capture's camera poses and moves
between them in 1.5 s along a minimum-jerk profile, base and arm together. Recorded:

- the camera (`sensor_msgs/Image`) at --rate-hz the whole time, with a `sensor_msgs/CameraInfo`
  (the capture's intrinsics, plumb_bob) of the same stamp; at rest the image is the capture's
  view, during a move the nearer view shifted by a few rows (motion, never a copy of a view);
- `/tf` at --tf-hz: map → odom → base_footprint → base_link → arm_lift_link → hand_palm_link,
  every edge but base_footprint → base_link moving (so poses come through a chain); the arm's
  edge jitters by up to --noise-m per axis and --noise-rad about a random axis, always (the
  encoders' quantisation);
- `/tf_static` (latched, once): base_footprint → base_link and hand_palm_link → the camera
  frame (the camera's mounting on the palm);
- `/hsrb/joint_states` at 50 Hz: unrelated to the import.

The capture's `world_from_camera` of view i is exactly map → camera at rest there (up to the
jitter). The genuine message classes come from Debian's python3-*-msgs, the writer is the
`rosbag` package: run with /usr/bin/python3 (tools/setup-ros.sh installs them).

Prints one JSON line: the views, the images written, the views' first and last rest stamps.
"""

import argparse
import json
import math
import os
import random

import rosbag
import rospy
from geometry_msgs.msg import Transform, TransformStamped, Quaternion, Vector3
from PIL import Image as PilImage
from sensor_msgs.msg import CameraInfo, Image, JointState
from std_msgs.msg import Header
from tf2_msgs.msg import TFMessage

REST_S = 1.0
MOVE_S = 1.5
T0_NS = 1_700_000_000_123_000_000
CAMERA_OFFSET_NS = 12_345_678  # the camera's clock is not TF's
LATENCY_NS = 3_000_000  # receive time after the stamp


# --- rigid transforms: (translation [x, y, z], quaternion [x, y, z, w]) ---

def qmul(a, b):
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return [
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    ]


def qconj(q):
    return [-q[0], -q[1], -q[2], q[3]]


def qnorm(q):
    n = math.sqrt(sum(c * c for c in q))
    return [c / n for c in q]


def rotate(q, v):
    x, y, z, _ = qmul(qmul(q, [v[0], v[1], v[2], 0.0]), qconj(q))
    return [x, y, z]


def compose(a, b):
    """a_from_b * b_from_c."""
    t = rotate(a[1], b[0])
    return ([a[0][i] + t[i] for i in range(3)], qnorm(qmul(a[1], b[1])))


def inverse(a):
    q = qconj(a[1])
    t = rotate(q, a[0])
    return ([-c for c in t], q)


def axis_angle(axis, angle):
    n = math.sqrt(sum(c * c for c in axis))
    s = math.sin(angle / 2.0)
    return [axis[0] / n * s, axis[1] / n * s, axis[2] / n * s, math.cos(angle / 2.0)]


def slerp(q0, q1, s):
    d = sum(a * b for a, b in zip(q0, q1))
    if d < 0.0:
        q1, d = [-c for c in q1], -d
    if d > 0.9995:
        return qnorm([a + s * (b - a) for a, b in zip(q0, q1)])
    theta = math.acos(d)
    w0 = math.sin((1.0 - s) * theta) / math.sin(theta)
    w1 = math.sin(s * theta) / math.sin(theta)
    return qnorm([w0 * a + w1 * b for a, b in zip(q0, q1)])


def lerp_pose(a, b, s):
    return ([a[0][i] + s * (b[0][i] - a[0][i]) for i in range(3)], slerp(a[1], b[1], s))


def min_jerk(tau):
    return tau ** 3 * (10.0 - 15.0 * tau + 6.0 * tau * tau)


def planar(x, y, yaw):
    return ([x, y, 0.0], axis_angle([0.0, 0.0, 1.0], yaw))


# --- the scene ---

# The hand camera's mounting on the palm (palm_from_camera): a few cm off the palm's centre,
# turned about the palm's z (the fingers' direction) and tilted slightly.
PALM_FROM_CAMERA = ([0.039, -0.012, -0.021], qnorm(qmul(axis_angle([0, 0, 1], math.pi / 2), axis_angle([1, 0, 0], 0.05))))
MAP_FROM_ODOM = planar(0.02, -0.01, 0.01)
BASE_FOOTPRINT_FROM_LINK = ([0.0, 0.0, 0.011], [0.0, 0.0, 0.0, 1.0])


def base_pose(palm, i):
    """The base under the arm at view i: behind and beside the palm, turning a little."""
    return planar(palm[0][0] - 0.45, palm[0][1] - 0.08, 0.04 * i)


def lift_height(i):
    return 0.25 + 0.03 * (i % 3)


class Timeline:
    """The views' rest intervals and the moves between them."""

    def __init__(self, palms):
        self.palms = palms
        self.bases = [base_pose(p, i) for i, p in enumerate(palms)]
        self.period_s = REST_S + MOVE_S
        self.end_s = len(palms) * REST_S + (len(palms) - 1) * MOVE_S

    def phase(self, t_s):
        """(view i, s): at rest at i when s == 0, else s in (0, 1) of the move i → i + 1."""
        i = min(int(t_s // self.period_s), len(self.palms) - 1)
        into = t_s - i * self.period_s
        if into <= REST_S or i == len(self.palms) - 1:
            return i, 0.0
        return i, (into - REST_S) / MOVE_S

    def at(self, t_s):
        """(map_from_palm, map_from_base_footprint, lift height) at t_s."""
        i, tau = self.phase(t_s)
        if tau == 0.0:
            return self.palms[i], self.bases[i], lift_height(i)
        s = min_jerk(tau)
        return (lerp_pose(self.palms[i], self.palms[i + 1], s),
                lerp_pose(self.bases[i], self.bases[i + 1], s),
                lift_height(i) + s * (lift_height(i + 1) - lift_height(i)))


def ros_time(ns):
    return rospy.Time(ns // 1_000_000_000, ns % 1_000_000_000)


def transform(parent, child, stamp_ns, pose):
    t, q = pose
    return TransformStamped(
        header=Header(stamp=ros_time(stamp_ns), frame_id=parent),
        child_frame_id=child,
        transform=Transform(translation=Vector3(*t), rotation=Quaternion(*q)),
    )


def jitter(rng, noise_m, noise_rad):
    if noise_m == 0.0 and noise_rad == 0.0:
        return ([0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0])
    t = [rng.uniform(-noise_m, noise_m) for _ in range(3)]
    axis = [rng.gauss(0.0, 1.0) for _ in range(3)]
    return (t, axis_angle(axis, rng.uniform(-noise_rad, noise_rad)))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("capture")
    ap.add_argument("out")
    ap.add_argument("--compression", choices=["none", "bz2", "lz4"], default="none")
    ap.add_argument("--encoding", choices=["rgb8", "bgr8", "mono8"], default="rgb8")
    ap.add_argument("--rate-hz", type=float, default=15.0)
    ap.add_argument("--tf-hz", type=float, default=100.0)
    ap.add_argument("--noise-m", type=float, default=5e-5)
    ap.add_argument("--noise-rad", type=float, default=5e-5)
    ap.add_argument("--views", type=int, default=0, help="only the first N views (0: all)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--image-topic", default="/hsrb/hand_camera/image_raw")
    ap.add_argument("--camera-info-topic", default="/hsrb/hand_camera/camera_info")
    ap.add_argument("--camera-frame", default="hand_camera_frame")
    ap.add_argument("--map-frame", default="map")
    args = ap.parse_args()

    camera = json.load(open(os.path.join(args.capture, "camera.json")))
    frames = json.load(open(os.path.join(args.capture, "frames.json")))["frames"]
    if args.views:
        frames = frames[: args.views]
    width, height = camera["width"], camera["height"]
    step = width * (1 if args.encoding == "mono8" else 3)
    views = []
    for f in frames:
        png = PilImage.open(os.path.join(args.capture, f["image"]))
        rgb = png.convert("L" if args.encoding == "mono8" else "RGB").tobytes()
        if args.encoding == "bgr8":
            bgr = bytearray(rgb)
            bgr[0::3], bgr[2::3] = rgb[2::3], rgb[0::3]
            rgb = bytes(bgr)
        views.append(rgb)
    palm_from_camera_inv = inverse(PALM_FROM_CAMERA)
    palms = []
    for f in frames:
        p = f["world_from_camera"]
        palms.append(compose((p["translation"], p["rotation_xyzw"]), palm_from_camera_inv))
    timeline = Timeline(palms)
    rng = random.Random(args.seed)

    fx, fy, cx, cy = camera["fx"], camera["fy"], camera["cx"], camera["cy"]

    def camera_info(stamp_ns):
        return CameraInfo(
            header=Header(stamp=ros_time(stamp_ns), frame_id=args.camera_frame),
            width=width, height=height, distortion_model="plumb_bob",
            D=list(camera["distortion"]),
            K=[fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0],
            R=[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            P=[fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0],
        )

    def image(stamp_ns, t_s):
        i, tau = timeline.phase(t_s)
        if tau == 0.0:
            data = views[i]
        else:
            near = views[i] if tau < 0.5 else views[i + 1]
            rows = max(1, int(40 * math.sin(math.pi * tau)))
            data = near[rows * step:] + near[: rows * step]
        return Image(header=Header(stamp=ros_time(stamp_ns), frame_id=args.camera_frame),
                     height=height, width=width, encoding=args.encoding, is_bigendian=0,
                     step=step, data=data)

    def tf(stamp_ns, t_s):
        map_from_palm, map_from_base, lift = timeline.at(t_s)
        odom_from_base = compose(inverse(MAP_FROM_ODOM), map_from_base)
        link_from_lift = ([0.0, 0.0, lift], [0.0, 0.0, 0.0, 1.0])
        map_from_lift = compose(compose(map_from_base, BASE_FOOTPRINT_FROM_LINK), link_from_lift)
        lift_from_palm = compose(compose(inverse(map_from_lift), map_from_palm),
                                 jitter(rng, args.noise_m, args.noise_rad))
        return TFMessage(transforms=[
            transform(args.map_frame, "odom", stamp_ns, MAP_FROM_ODOM),
            transform("odom", "base_footprint", stamp_ns, odom_from_base),
            transform("base_link", "arm_lift_link", stamp_ns, link_from_lift),
            transform("arm_lift_link", "hand_palm_link", stamp_ns, lift_from_palm),
        ])

    def joints(stamp_ns, t_s):
        _, _, lift = timeline.at(t_s)
        return JointState(header=Header(stamp=ros_time(stamp_ns)),
                          name=["arm_lift_joint", "arm_flex_joint", "wrist_roll_joint"],
                          position=[lift - 0.25, -0.3, 0.1 * t_s], velocity=[], effort=[])

    # Every message as (receive time, order, kind, stamp), written in time order.
    end_ns = T0_NS + int(round(timeline.end_s * 1e9))
    events = []
    tf_start_ns = T0_NS - 200_000_000  # TF runs before the camera
    k = 0
    while tf_start_ns + int(round(k * 1e9 / args.tf_hz)) <= end_ns + 100_000_000:
        events.append(("tf", tf_start_ns + int(round(k * 1e9 / args.tf_hz))))
        k += 1
    k = 0
    while T0_NS + CAMERA_OFFSET_NS + int(round(k * 1e9 / args.rate_hz)) <= end_ns:
        events.append(("image", T0_NS + CAMERA_OFFSET_NS + int(round(k * 1e9 / args.rate_hz))))
        k += 1
    k = 0
    while T0_NS + k * 20_000_000 <= end_ns:
        events.append(("joints", T0_NS + k * 20_000_000))
        k += 1
    events.sort(key=lambda e: (e[1], e[0]))

    images = 0
    with rosbag.Bag(args.out, "w", compression=args.compression) as bag:
        static = TFMessage(transforms=[
            transform("base_footprint", "base_link", tf_start_ns, BASE_FOOTPRINT_FROM_LINK),
            transform("hand_palm_link", args.camera_frame, tf_start_ns, PALM_FROM_CAMERA),
        ])
        bag.write("/tf_static", static, ros_time(tf_start_ns + LATENCY_NS))
        for kind, stamp_ns in events:
            t_s = (stamp_ns - T0_NS) / 1e9
            received = ros_time(stamp_ns + LATENCY_NS)
            if kind == "tf":
                bag.write("/tf", tf(stamp_ns, max(t_s, 0.0)), received)
            elif kind == "image":
                bag.write(args.image_topic, image(stamp_ns, t_s), received)
                bag.write(args.camera_info_topic, camera_info(stamp_ns), received)
                images += 1
            else:
                bag.write("/hsrb/joint_states", joints(stamp_ns, t_s), received)
    print(json.dumps({"views": len(views), "images": images,
                      "rest_s": REST_S, "move_s": MOVE_S}))


if __name__ == "__main__":
    main()
