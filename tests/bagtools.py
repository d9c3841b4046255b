"""Writing hand-made bags with rosbags for tests: arbitrary topics, encodings and stamps, so
bad-input cases are real bags, not mocks."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from rosbags.typesys import Stores, get_typestore


class BagBuilder:
    """Collects messages, then writes a ROS1 `.bag` or a ROS2 bag folder."""

    def __init__(self, ros1: bool = True) -> None:
        self.ros1 = ros1
        self.ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
        self.messages: list[tuple[str, str, int, object]] = []

    def _header(self, stamp_s: float, frame: str = "cam"):
        T = self.ts.types
        sec = int(np.floor(stamp_s))
        t = T["builtin_interfaces/msg/Time"](sec=sec, nanosec=int(round((stamp_s - sec) * 1e9)))
        if self.ros1:
            return T["std_msgs/msg/Header"](seq=0, stamp=t, frame_id=frame)
        return T["std_msgs/msg/Header"](stamp=t, frame_id=frame)

    def image(self, topic: str, stamp_s: float, array: np.ndarray, encoding: str) -> None:
        h, w = array.shape[:2]
        data = np.ascontiguousarray(array).view(np.uint8).reshape(-1)
        msg = self.ts.types["sensor_msgs/msg/Image"](
            header=self._header(stamp_s), height=h, width=w, encoding=encoding, is_bigendian=0,
            step=data.size // h, data=data)
        self.messages.append((topic, "sensor_msgs/msg/Image", int(stamp_s * 1e9), msg))

    def compressed(self, topic: str, stamp_s: float, payload: bytes, fmt: str) -> None:
        msg = self.ts.types["sensor_msgs/msg/CompressedImage"](
            header=self._header(stamp_s), format=fmt, data=np.frombuffer(payload, dtype=np.uint8))
        self.messages.append((topic, "sensor_msgs/msg/CompressedImage", int(stamp_s * 1e9), msg))

    def camera_info(self, topic: str, stamp_s: float, fx: float, fy: float, cx: float, cy: float, w: int, h: int) -> None:
        T = self.ts.types
        K = np.array([fx, 0, cx, 0, fy, cy, 0, 0, 1], dtype=np.float64)
        cal = dict(D=np.zeros(5), K=K, R=np.eye(3).reshape(-1), P=np.zeros(12))
        if not self.ros1:
            cal = {k.lower(): v for k, v in cal.items()}
        roi = T["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
        msg = T["sensor_msgs/msg/CameraInfo"](header=self._header(stamp_s), height=h, width=w,
                                             distortion_model="plumb_bob", binning_x=0, binning_y=0, roi=roi, **cal)
        self.messages.append((topic, "sensor_msgs/msg/CameraInfo", int(stamp_s * 1e9), msg))

    def write(self, path: Path) -> Path:
        if self.ros1:
            from rosbags.rosbag1 import Writer

            writer = Writer(path)
        else:
            from rosbags.rosbag2 import Writer

            writer = Writer(path, version=9)
        serialize = self.ts.serialize_ros1 if self.ros1 else self.ts.serialize_cdr
        with writer:
            conns = {}
            for topic, msgtype, stamp_ns, msg in sorted(self.messages, key=lambda m: m[2]):
                if topic not in conns:
                    conns[topic] = writer.add_connection(topic, msgtype, typestore=self.ts)
                writer.write(conns[topic], stamp_ns, serialize(msg, msgtype))
        return path


def simple_rgbd(builder: BagBuilder, n: int = 5, size: tuple[int, int] = (64, 48), *, info: bool = True,
                colour: bool = True, depth: bool = True, depth_size: tuple[int, int] | None = None,
                colour_encoding: str = "rgb8", depth_encoding: str = "16UC1", depth_offset_s: float = 0.0) -> BagBuilder:
    """n frames of a textured colour image and a depth ramp, at 30 Hz."""
    w, h = size
    rng = np.random.default_rng(0)
    for i in range(n):
        t = 1.0 + i / 30.0
        if colour:
            if colour_encoding in ("rgb8", "bgr8"):
                builder.image("/camera/rgb/image_raw", t, rng.integers(0, 255, (h, w, 3), dtype=np.uint8), colour_encoding)
            else:
                builder.image("/camera/rgb/image_raw", t, rng.integers(0, 255, (h, w, 2), dtype=np.uint8), colour_encoding)
        if depth:
            dw, dh = depth_size or size
            mm = np.full((dh, dw), 1000 + 10 * i, dtype=np.uint16)
            if depth_encoding == "16UC1":
                builder.image("/camera/depth/image_raw", t + depth_offset_s, mm, "16UC1")
            elif depth_encoding == "32FC1":
                builder.image("/camera/depth/image_raw", t + depth_offset_s, (mm / 1000.0).astype(np.float32), "32FC1")
            else:
                builder.image("/camera/depth/image_raw", t + depth_offset_s, mm.astype(np.uint8), depth_encoding)
        if info:
            builder.camera_info("/camera/rgb/camera_info", t, 50.0, 50.0, w / 2, h / 2, w, h)
    return builder
