"""Writing any source as a ROS1 or ROS2 bag with rosbags: colour, depth, camera_info and, when
the source has ground truth, a geometry_msgs/PoseStamped ground-truth topic.

Raw: Image rgb8 and Image 16UC1 (mm). Compressed: CompressedImage jpeg (or png) colour and the
compressedDepth transport (12-byte header + 16-bit PNG, mm). The bag is written under a
temporary name and renamed when complete, so a failed conversion leaves no half bag."""

from __future__ import annotations

import os
import shutil
from pathlib import Path
from typing import Callable

import numpy as np

from slam.errors import InputError
from slam.sources.base import Source, depth_m_to_mm
from slam.sources.ros_messages import encode_colour, encode_compressed_depth_png
from slam.types import CameraIntrinsics
from slam.trajectory import poses_at, pose_to_tum_row

RGB_TOPIC = "/camera/rgb/image_raw"
DEPTH_TOPIC = "/camera/depth_registered/image_raw"
UNREGISTERED_DEPTH_TOPIC = "/camera/depth/image_raw"  # a source whose depth is not registered (7-Scenes)
INFO_TOPIC = "/camera/rgb/camera_info"
DEPTH_INFO_TOPIC = "/camera/depth/camera_info"  # openni: the depth camera's own, beside unregistered depth
GT_TOPIC = "/ground_truth/pose"
CAMERA_FRAME = "camera_rgb_optical_frame"
DEPTH_FRAME = "camera_depth_optical_frame"


def _remove(path: Path) -> None:
    if path.is_dir():
        shutil.rmtree(path)
    elif path.exists():
        path.unlink()


class _Messages:
    """The messages of one bag, serialised: its type store, ROS1 or ROS2, the cameras' infos
    (`depth_camera`: the depth camera's own, where it is not the colour one)."""

    def __init__(self, ros1: bool, camera, compressed: bool, rgb_format: str, depth_camera: CameraIntrinsics | None = None) -> None:
        from rosbags.typesys import Stores, get_typestore

        self.ros1, self.compressed, self.rgb_format = ros1, compressed, rgb_format
        self.ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
        self.serialize = self.ts.serialize_ros1 if ros1 else self.ts.serialize_cdr
        self.T = self.ts.types
        self.img_type = "sensor_msgs/msg/CompressedImage" if compressed else "sensor_msgs/msg/Image"
        self.camera, self.depth_camera = camera, depth_camera

    def header(self, stamp_s: float, frame_id: str):
        Time, Header = self.T["builtin_interfaces/msg/Time"], self.T["std_msgs/msg/Header"]
        sec = int(np.floor(stamp_s))
        nsec = min(int(round((stamp_s - sec) * 1e9)), 999_999_999)
        if self.ros1:
            return Header(seq=0, stamp=Time(sec=sec, nanosec=nsec), frame_id=frame_id)
        return Header(stamp=Time(sec=sec, nanosec=nsec), frame_id=frame_id)

    def images(self, frame) -> tuple[bytes, bytes]:
        """The frame's colour and depth messages (raw or compressed)."""
        T = self.T
        h = self.header(frame.stamp_s, CAMERA_FRAME)
        depth_mm = depth_m_to_mm(frame.depth_m)
        H, W = frame.depth_m.shape
        if self.compressed:
            CImage = T["sensor_msgs/msg/CompressedImage"]
            m_rgb = CImage(header=h, format=f"rgb8; {self.rgb_format} compressed bgr8",
                           data=np.frombuffer(encode_colour(frame.rgb, self.rgb_format), dtype=np.uint8))
            m_depth = CImage(header=h, format="16UC1; compressedDepth png",
                             data=np.frombuffer(encode_compressed_depth_png(depth_mm), dtype=np.uint8))
        else:
            Image = T["sensor_msgs/msg/Image"]
            m_rgb = Image(header=h, height=H, width=W, encoding="rgb8", is_bigendian=0, step=W * 3,
                          data=np.ascontiguousarray(frame.rgb).reshape(-1))
            m_depth = Image(header=h, height=H, width=W, encoding="16UC1", is_bigendian=0, step=W * 2,
                            data=depth_mm.view(np.uint8).reshape(-1))
        return self.serialize(m_rgb, self.img_type), self.serialize(m_depth, self.img_type)

    def camera_info(self, stamp_s: float, depth: bool = False) -> bytes:
        """The colour camera's CameraInfo (`depth`: the depth camera's), pinhole, no distortion."""
        T, cam = self.T, self.depth_camera if depth else self.camera
        K = np.array([cam.fx, 0, cam.cx, 0, cam.fy, cam.cy, 0, 0, 1], dtype=np.float64)
        P = np.array([cam.fx, 0, cam.cx, 0, 0, cam.fy, cam.cy, 0, 0, 0, 1, 0], dtype=np.float64)
        R, D = np.eye(3).reshape(-1), np.zeros(5)
        cal = {"D": D, "K": K, "R": R, "P": P} if self.ros1 else {"d": D, "k": K, "r": R, "p": P}
        Info, Roi = T["sensor_msgs/msg/CameraInfo"], T["sensor_msgs/msg/RegionOfInterest"]
        m_info = Info(header=self.header(stamp_s, DEPTH_FRAME if depth else CAMERA_FRAME), height=cam.height, width=cam.width,
                      distortion_model="plumb_bob", binning_x=0, binning_y=0,
                      roi=Roi(x_offset=0, y_offset=0, height=0, width=0, do_rectify=False), **cal)
        return self.serialize(m_info, "sensor_msgs/msg/CameraInfo")

    def pose(self, stamp_s: float, T_world_cam: np.ndarray) -> bytes:
        T = self.T
        Pose, Point, Quat = T["geometry_msgs/msg/Pose"], T["geometry_msgs/msg/Point"], T["geometry_msgs/msg/Quaternion"]
        r = pose_to_tum_row(T_world_cam)
        m_gt = T["geometry_msgs/msg/PoseStamped"](header=self.header(stamp_s, "world"), pose=Pose(
            position=Point(x=r[0], y=r[1], z=r[2]), orientation=Quat(x=r[3], y=r[4], z=r[5], w=r[6])))
        return self.serialize(m_gt, "geometry_msgs/msg/PoseStamped")


def _open_writer(tmp: Path, ros1: bool, storage: str):
    if ros1:
        from rosbags.rosbag1 import Writer

        return Writer(tmp)
    from rosbags.rosbag2 import StoragePlugin, Writer

    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    return Writer(tmp, version=9, storage_plugin=plugin)


def _write_frames(writer, msgs: _Messages, source: Source, damage) -> int:
    """Every frame of `source` into the open `writer`; returns how many."""
    ts, compressed = msgs.ts, msgs.compressed
    gt = source.ground_truth
    rgb_topic = RGB_TOPIC + ("/compressed" if compressed else "")
    # the depth topic says whether depth is registered to colour, as ROS drivers name it
    depth_topic = (DEPTH_TOPIC if source.depth_registered else UNREGISTERED_DEPTH_TOPIC) + ("/compressedDepth" if compressed else "")
    c_rgb = writer.add_connection(rgb_topic, msgs.img_type, typestore=ts)
    c_depth = writer.add_connection(depth_topic, msgs.img_type, typestore=ts)
    c_info = writer.add_connection(INFO_TOPIC, "sensor_msgs/msg/CameraInfo", typestore=ts)
    c_depth_info = None if msgs.depth_camera is None else writer.add_connection(DEPTH_INFO_TOPIC, "sensor_msgs/msg/CameraInfo", typestore=ts)
    c_gt = writer.add_connection(GT_TOPIC, "geometry_msgs/msg/PoseStamped", typestore=ts) if gt is not None else None
    count = 0
    last_ns = -1
    for frame in source:
        # Log time as a recorder writes it: always increasing, even where header stamps are not.
        stamp_ns = max(int(round(frame.stamp_s * 1e9)), last_ns + 1)
        last_ns = stamp_ns
        raw_rgb, raw_depth = msgs.images(frame)
        if damage is not None:
            raw_rgb, raw_depth = damage(count, bytes(raw_rgb)), damage(count, bytes(raw_depth))
        writer.write(c_rgb, stamp_ns, raw_rgb)
        writer.write(c_depth, stamp_ns, raw_depth)
        writer.write(c_info, stamp_ns, msgs.camera_info(frame.stamp_s))
        if c_depth_info is not None:
            writer.write(c_depth_info, stamp_ns, msgs.camera_info(frame.stamp_s, depth=True))
        if c_gt is not None:
            mask, poses = poses_at(gt, np.array([frame.stamp_s]), 0.02)
            if mask[0]:
                writer.write(c_gt, stamp_ns, msgs.pose(frame.stamp_s, poses[0]))
        count += 1
    return count


def write_bag(
    source: Source,
    out: str | Path,
    *,
    format: str = "ros1",
    compressed: bool = False,
    storage: str = "sqlite3",
    rgb_format: str = "jpeg",
    overwrite: bool = False,
    damage: Callable[[int, bytes], bytes] | None = None,
    colour_camera: CameraIntrinsics | None = None,
) -> int:
    """Write `source` to `out` (a .bag file for ros1; a bag folder for ros2). Returns frames written.
    `damage(frame_index, serialised_message)`, used by `slam perturb`, may alter the bytes of
    each image message before it is written. `colour_camera`: the colour camera where it is not
    the source's (depth) camera and depth is not registered: then the colour CameraInfo carries
    it and DEPTH_INFO_TOPIC the source's camera, as openni drivers publish them."""
    out = Path(out)
    if format not in ("ros1", "ros2"):
        raise InputError(out, f"bag format must be ros1 or ros2, got {format}")
    if storage not in ("sqlite3", "mcap"):
        raise InputError(out, f"ROS2 storage must be sqlite3 or mcap, got {storage}")
    if out.exists():
        if not overwrite:
            raise InputError(out, "exists already (use --overwrite to replace it)")
    if not out.parent.exists():
        out.parent.mkdir(parents=True)
    tmp = out.with_name(f".{out.name}.partial{os.getpid()}")
    _remove(tmp)
    ros1 = format == "ros1"
    depth_cam = source.camera
    two_cameras = colour_camera is not None and colour_camera != depth_cam and not source.depth_registered
    msgs = _Messages(ros1, colour_camera if two_cameras else depth_cam, compressed, rgb_format, depth_cam if two_cameras else None)
    writer = _open_writer(tmp, ros1, storage)
    try:
        writer.open()
        count = _write_frames(writer, msgs, source, damage)
        writer.close()
    except BaseException:
        try:
            writer.close()
        except Exception:
            pass
        _remove(tmp)
        raise
    if out.exists():
        _remove(out)
    os.replace(tmp, out)
    if not ros1:
        # rosbags names the storage file after the folder: rename it to match the final name.
        for f in out.iterdir():
            if f.name.startswith(tmp.name):
                new = out / (out.name + f.name[len(tmp.name):])
                f.rename(new)
                meta = out / "metadata.yaml"
                meta.write_text(meta.read_text().replace(f.name, new.name))
    return count
