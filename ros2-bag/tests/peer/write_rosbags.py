#!/usr/bin/env python3
"""Write a small rosbag2 (MCAP storage) with the `rosbags` library — a writer nobody here wrote —
and the values it holds as JSON, for ros2-bag's reader test (tests/data/rosbags/).

    python write_rosbags.py OUT_DIR
"""
import json
import shutil
import sys
from pathlib import Path

import numpy as np
from rosbags.rosbag2 import Writer
from rosbags.rosbag2.enums import StoragePlugin
from rosbags.typesys import Stores, get_typestore

ts = get_typestore(Stores.ROS2_HUMBLE)
T = ts.types
Time = T["builtin_interfaces/msg/Time"]
Header = T["std_msgs/msg/Header"]
Point = T["geometry_msgs/msg/Point"]
Quat = T["geometry_msgs/msg/Quaternion"]
Vec3 = T["geometry_msgs/msg/Vector3"]
Pose = T["geometry_msgs/msg/Pose"]
PoseCov = T["geometry_msgs/msg/PoseWithCovariance"]
Twist = T["geometry_msgs/msg/Twist"]
TwistCov = T["geometry_msgs/msg/TwistWithCovariance"]


def header(t, frame):
    sec = int(np.floor(t))
    return Header(stamp=Time(sec=sec, nanosec=int(round((t - sec) * 1e9))), frame_id=frame)


def main():
    out = Path(sys.argv[1])
    if out.exists():
        shutil.rmtree(out)
    expected = {"odom": [], "imu": [], "joints": [], "tf_static": []}
    with Writer(out, version=8, storage_plugin=StoragePlugin.MCAP) as w:
        odom_c = w.add_connection("/wheel/odometry", "nav_msgs/msg/Odometry", typestore=ts)
        imu_c = w.add_connection("/imu/data", "sensor_msgs/msg/Imu", typestore=ts)
        js_c = w.add_connection("/joint_states", "sensor_msgs/msg/JointState", typestore=ts)
        tf_c = w.add_connection("/tf_static", "tf2_msgs/msg/TFMessage", typestore=ts)
        tf = T["tf2_msgs/msg/TFMessage"](transforms=[T["geometry_msgs/msg/TransformStamped"](
            header=header(0.0, "base_link"), child_frame_id="imu_link",
            transform=T["geometry_msgs/msg/Transform"](
                translation=Vec3(x=0.1, y=-0.2, z=0.3),
                rotation=Quat(x=0.0, y=0.0, z=np.sin(0.25), w=np.cos(0.25))))])
        w.write(tf_c, 0, ts.serialize_cdr(tf, "tf2_msgs/msg/TFMessage"))
        expected["tf_static"].append([0.1, -0.2, 0.3, 0.0, 0.0, float(np.sin(0.25)), float(np.cos(0.25))])
        for k in range(20):
            t = 1.0 + 0.05 * k
            cov = np.arange(36, dtype=np.float64) * 1e-3 + k
            pose = Pose(position=Point(x=0.5 * t, y=-0.1 * k, z=0.0),
                        orientation=Quat(x=0.0, y=0.0, z=np.sin(0.01 * k), w=np.cos(0.01 * k)))
            twist = Twist(linear=Vec3(x=0.5, y=0.0, z=0.0), angular=Vec3(x=0.0, y=0.0, z=0.02 * k))
            odom = T["nav_msgs/msg/Odometry"](header=header(t, "odom"), child_frame_id="base_link",
                                              pose=PoseCov(pose=pose, covariance=cov),
                                              twist=TwistCov(twist=twist, covariance=cov * 2))
            w.write(odom_c, int(t * 1e9), ts.serialize_cdr(odom, "nav_msgs/msg/Odometry"))
            expected["odom"].append({"t": t, "x": 0.5 * t, "y": -0.1 * k, "qz": float(np.sin(0.01 * k)),
                                     "vx": 0.5, "wz": 0.02 * k, "cov": cov.tolist()})
            imu = T["sensor_msgs/msg/Imu"](header=header(t + 0.01, "imu_link"),
                                           orientation=Quat(x=0.0, y=0.0, z=0.0, w=1.0),
                                           orientation_covariance=np.full(9, -1.0) * np.eye(3).flatten() + 0.0,
                                           angular_velocity=Vec3(x=0.01, y=-0.02, z=0.03 * k),
                                           angular_velocity_covariance=np.eye(3).flatten() * 1e-4,
                                           linear_acceleration=Vec3(x=0.1, y=0.0, z=9.81),
                                           linear_acceleration_covariance=np.eye(3).flatten() * 1e-2)
            w.write(imu_c, int((t + 0.01) * 1e9), ts.serialize_cdr(imu, "sensor_msgs/msg/Imu"))
            expected["imu"].append({"t": t + 0.01, "wz": 0.03 * k, "az": 9.81})
            js = T["sensor_msgs/msg/JointState"](header=header(t, ""), name=["left_wheel", "right_wheel"],
                                                 position=np.array([0.1 * k, 0.12 * k]),
                                                 velocity=np.array([], dtype=np.float64),
                                                 effort=np.array([], dtype=np.float64))
            w.write(js_c, int(t * 1e9), ts.serialize_cdr(js, "sensor_msgs/msg/JointState"))
            expected["joints"].append([0.1 * k, 0.12 * k])
    (out / "expected.json").write_text(json.dumps(expected, indent=1))


if __name__ == "__main__":
    main()
