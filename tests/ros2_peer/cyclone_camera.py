"""A camera on Eclipse Cyclone DDS (the DDS of ROS 2's rmw_cyclonedds), for the interop test.

Publishes sensor_msgs/Image and sensor_msgs/CameraInfo with ROS 2's type and topic names
(rt/camera/image_raw, sensor_msgs::msg::dds_::Image_), and listens on rt/cmd_vel
(geometry_msgs/Twist) and rt/homing/status (std_msgs/String). Prints what it heard as JSON.

    python cyclone_camera.py --domain D --rgb FILE --width W --height H --k fx,fy,cx,cy
"""

import argparse
import json
import sys
import time
from dataclasses import dataclass

from cyclonedds.core import Policy, Qos
from cyclonedds.domain import DomainParticipant
from cyclonedds.idl import IdlStruct
from cyclonedds.idl.types import array, float64, int32, sequence, uint8, uint32
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration


@dataclass
class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    sec: int32
    nanosec: uint32


@dataclass
class Header(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    stamp: Time
    frame_id: str


@dataclass
class Image(IdlStruct, typename="sensor_msgs::msg::dds_::Image_"):
    header: Header
    height: uint32
    width: uint32
    encoding: str
    is_bigendian: uint8
    step: uint32
    data: sequence[uint8]


@dataclass
class RegionOfInterest(IdlStruct, typename="sensor_msgs::msg::dds_::RegionOfInterest_"):
    x_offset: uint32
    y_offset: uint32
    height: uint32
    width: uint32
    do_rectify: bool


@dataclass
class CameraInfo(IdlStruct, typename="sensor_msgs::msg::dds_::CameraInfo_"):
    header: Header
    height: uint32
    width: uint32
    distortion_model: str
    d: sequence[float64]
    k: array[float64, 9]
    r: array[float64, 9]
    p: array[float64, 12]
    binning_x: uint32
    binning_y: uint32
    roi: RegionOfInterest


@dataclass
class Vector3(IdlStruct, typename="geometry_msgs::msg::dds_::Vector3_"):
    x: float64
    y: float64
    z: float64


@dataclass
class Twist(IdlStruct, typename="geometry_msgs::msg::dds_::Twist_"):
    linear: Vector3
    angular: Vector3


@dataclass
class String(IdlStruct, typename="std_msgs::msg::dds_::String_"):
    data: str


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--domain", type=int, required=True)
    ap.add_argument("--rgb", required=True, help="raw rgb8 bytes, row-major")
    ap.add_argument("--width", type=int, required=True)
    ap.add_argument("--height", type=int, required=True)
    ap.add_argument("--k", required=True, help="fx,fy,cx,cy")
    ap.add_argument("--frames", type=int, default=40)
    ap.add_argument("--rate", type=float, default=10.0)
    ap.add_argument("--timeout", type=float, default=60.0)
    a = ap.parse_args()
    fx, fy, cx, cy = (float(v) for v in a.k.split(","))
    data = open(a.rgb, "rb").read()
    assert len(data) == a.width * a.height * 3, "rgb file size"

    # ROS 2's wire format is XCDR1 (plain CDR); reliable, keep-last, as a camera driver's.
    qos = Qos(
        Policy.Reliability.Reliable(max_blocking_time=duration(milliseconds=100)),
        Policy.History.KeepLast(10),
        Policy.DataRepresentation(use_cdrv0_representation=True),
    )
    dp = DomainParticipant(a.domain)
    image_w = DataWriter(dp, Topic(dp, "rt/camera/image_raw", Image, qos=qos), qos=qos)
    info_w = DataWriter(dp, Topic(dp, "rt/camera/camera_info", CameraInfo, qos=qos), qos=qos)
    twist_r = DataReader(dp, Topic(dp, "rt/cmd_vel", Twist, qos=qos), qos=qos)
    status_r = DataReader(dp, Topic(dp, "rt/homing/status", String, qos=qos), qos=qos)

    info = CameraInfo(
        header=Header(stamp=Time(0, 0), frame_id="camera"),
        height=a.height,
        width=a.width,
        distortion_model="plumb_bob",
        d=[0.0] * 5,
        k=[fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0],
        r=[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p=[fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0],
        binning_x=0,
        binning_y=0,
        roi=RegionOfInterest(0, 0, 0, 0, False),
    )
    twists, statuses = [], []
    start = time.monotonic()
    k = 0
    while time.monotonic() - start < a.timeout:
        # Frames until the node has answered `frames` of them with a status line.
        homing = [s for s in statuses if s.get("phase") == "homing" and s.get("t") is not None]
        if len(homing) >= a.frames:
            break
        stamp = 1000.0 + k / a.rate
        sec = int(stamp)
        t = Time(sec, int(round((stamp - sec) * 1e9)))
        info.header = Header(stamp=t, frame_id="camera")
        info_w.write(info)
        image_w.write(
            Image(
                header=Header(stamp=t, frame_id="camera"),
                height=a.height,
                width=a.width,
                encoding="rgb8",
                is_bigendian=0,
                step=a.width * 3,
                data=data,
            )
        )
        k += 1
        end = time.monotonic() + 1.0 / a.rate
        while time.monotonic() < end:
            for tw in twist_r.take(N=100):
                twists.append([tw.linear.x, tw.linear.y, tw.linear.z, tw.angular.x, tw.angular.y, tw.angular.z])
            for st in status_r.take(N=100):
                statuses.append(json.loads(st.data))
            time.sleep(0.002)
    json.dump({"frames_sent": k, "twists": twists, "statuses": statuses}, sys.stdout)
    print()


if __name__ == "__main__":
    main()
