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


def _camera_info(Info, Roi, header, cam: CameraIntrinsics, ros1: bool):
    """A sensor_msgs/CameraInfo of the pinhole `cam`, no distortion."""
    K = np.array([cam.fx, 0, cam.cx, 0, cam.fy, cam.cy, 0, 0, 1], dtype=np.float64)
    P = np.array([cam.fx, 0, cam.cx, 0, 0, cam.fy, cam.cy, 0, 0, 0, 1, 0], dtype=np.float64)
    R = np.eye(3).reshape(-1)
    D = np.zeros(5)
    cal = {"D": D, "K": K, "R": R, "P": P} if ros1 else {"d": D, "k": K, "r": R, "p": P}
    return Info(header=header, height=cam.height, width=cam.width, distortion_model="plumb_bob",
                binning_x=0, binning_y=0, roi=Roi(x_offset=0, y_offset=0, height=0, width=0, do_rectify=False), **cal)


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
    from rosbags.typesys import Stores, get_typestore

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
    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    serialize = ts.serialize_ros1 if ros1 else ts.serialize_cdr
    T = ts.types
    Time, Header = T["builtin_interfaces/msg/Time"], T["std_msgs/msg/Header"]

    def header(stamp_s: float, frame_id: str):
        sec = int(np.floor(stamp_s))
        nsec = min(int(round((stamp_s - sec) * 1e9)), 999_999_999)
        if ros1:
            return Header(seq=0, stamp=Time(sec=sec, nanosec=nsec), frame_id=frame_id)
        return Header(stamp=Time(sec=sec, nanosec=nsec), frame_id=frame_id)

    if ros1:
        from rosbags.rosbag1 import Writer

        writer = Writer(tmp)
    else:
        from rosbags.rosbag2 import StoragePlugin, Writer

        plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
        writer = Writer(tmp, version=9, storage_plugin=plugin)

    depth_cam = source.camera
    two_cameras = colour_camera is not None and colour_camera != depth_cam and not source.depth_registered
    cam = colour_camera if two_cameras else depth_cam
    gt = source.ground_truth
    count = 0
    try:
        writer.open()
        img_type = "sensor_msgs/msg/CompressedImage" if compressed else "sensor_msgs/msg/Image"
        rgb_topic = RGB_TOPIC + ("/compressed" if compressed else "")
        # the depth topic says whether depth is registered to colour, as ROS drivers name it
        depth_topic = (DEPTH_TOPIC if source.depth_registered else UNREGISTERED_DEPTH_TOPIC) + ("/compressedDepth" if compressed else "")
        c_rgb = writer.add_connection(rgb_topic, img_type, typestore=ts)
        c_depth = writer.add_connection(depth_topic, img_type, typestore=ts)
        c_info = writer.add_connection(INFO_TOPIC, "sensor_msgs/msg/CameraInfo", typestore=ts)
        c_depth_info = writer.add_connection(DEPTH_INFO_TOPIC, "sensor_msgs/msg/CameraInfo", typestore=ts) if two_cameras else None
        c_gt = writer.add_connection(GT_TOPIC, "geometry_msgs/msg/PoseStamped", typestore=ts) if gt is not None else None
        Image, CImage, Info = T["sensor_msgs/msg/Image"], T["sensor_msgs/msg/CompressedImage"], T["sensor_msgs/msg/CameraInfo"]
        Roi = T["sensor_msgs/msg/RegionOfInterest"]
        Pose, Point, Quat = T["geometry_msgs/msg/Pose"], T["geometry_msgs/msg/Point"], T["geometry_msgs/msg/Quaternion"]
        PoseStamped = T["geometry_msgs/msg/PoseStamped"]
        last_ns = -1
        for frame in source:
            # Log time as a recorder writes it: always increasing, even where header stamps are not.
            stamp_ns = max(int(round(frame.stamp_s * 1e9)), last_ns + 1)
            last_ns = stamp_ns
            h = header(frame.stamp_s, CAMERA_FRAME)
            depth_mm = depth_m_to_mm(frame.depth_m)
            H, W = frame.depth_m.shape
            if compressed:
                m_rgb = CImage(header=h, format=f"rgb8; {rgb_format} compressed bgr8",
                               data=np.frombuffer(encode_colour(frame.rgb, rgb_format), dtype=np.uint8))
                m_depth = CImage(header=h, format="16UC1; compressedDepth png",
                                 data=np.frombuffer(encode_compressed_depth_png(depth_mm), dtype=np.uint8))
            else:
                m_rgb = Image(header=h, height=H, width=W, encoding="rgb8", is_bigendian=0, step=W * 3,
                              data=np.ascontiguousarray(frame.rgb).reshape(-1))
                m_depth = Image(header=h, height=H, width=W, encoding="16UC1", is_bigendian=0, step=W * 2,
                                data=depth_mm.view(np.uint8).reshape(-1))
            m_info = _camera_info(Info, Roi, h, cam, ros1)
            raw_rgb, raw_depth = serialize(m_rgb, img_type), serialize(m_depth, img_type)
            if damage is not None:
                raw_rgb, raw_depth = damage(count, bytes(raw_rgb)), damage(count, bytes(raw_depth))
            writer.write(c_rgb, stamp_ns, raw_rgb)
            writer.write(c_depth, stamp_ns, raw_depth)
            writer.write(c_info, stamp_ns, serialize(m_info, "sensor_msgs/msg/CameraInfo"))
            if c_depth_info is not None:
                m_dinfo = _camera_info(Info, Roi, header(frame.stamp_s, DEPTH_FRAME), depth_cam, ros1)
                writer.write(c_depth_info, stamp_ns, serialize(m_dinfo, "sensor_msgs/msg/CameraInfo"))
            if c_gt is not None:
                mask, poses = poses_at(gt, np.array([frame.stamp_s]), 0.02)
                if mask[0]:
                    r = pose_to_tum_row(poses[0])
                    m_gt = PoseStamped(header=header(frame.stamp_s, "world"), pose=Pose(
                        position=Point(x=r[0], y=r[1], z=r[2]), orientation=Quat(x=r[3], y=r[4], z=r[5], w=r[6])))
                    writer.write(c_gt, stamp_ns, serialize(m_gt, "geometry_msgs/msg/PoseStamped"))
            count += 1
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
