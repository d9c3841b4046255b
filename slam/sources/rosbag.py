"""ROS1 (.bag) and ROS2 (.db3 / .mcap, file or bag folder) sources, read with rosbags.

Topics are chosen by message type and name (overridable in `source.*_topic`). Colour and depth
are paired by header stamp, nearest within `source.sync_tolerance_s`, one to one. Reading is
lazy: a first pass reads only the header stamps (no image decoding); iterating then decodes the
paired messages as they stream by, holding at most a few undecoded messages in memory.
A message that cannot be read ends the stream: the frames before it are yielded and the damage
is reported in `problems`."""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import numpy as np

from slam.config import SlamConfig
from slam.errors import InputError
from slam.sources.base import Source, check_frame_shapes, select_frames
from slam.trajectory import associate_stamps
from slam.sources.ros_messages import (
    MessageError,
    camera_from_info,
    decode_colour_image,
    decode_compressed_colour,
    decode_compressed_depth,
    decode_depth_image,
    header_stamp_from_raw,
)
from slam.types import CameraIntrinsics, RGBDFrame, SourceInfo, Trajectory

IMAGE = "sensor_msgs/msg/Image"
COMPRESSED = "sensor_msgs/msg/CompressedImage"
INFO = "sensor_msgs/msg/CameraInfo"
POSE_TYPES = ("geometry_msgs/msg/PoseStamped", "geometry_msgs/msg/TransformStamped", "nav_msgs/msg/Odometry")


@dataclass
class _Topic:
    name: str
    msgtype: str
    count: int


def _bag_paths(path: Path) -> tuple[list[Path], str]:
    """rosbags wants a .bag file (ROS1) or a bag folder / storage file (ROS2)."""
    if path.is_file() and path.suffix == ".bag":
        return [path], "ros1"
    if path.is_dir():
        if not (path / "metadata.yaml").exists():
            raise InputError(path, "folder has no metadata.yaml: not a ROS2 bag")
        return [path], "ros2"
    if path.suffix in (".db3", ".mcap"):
        return [path], "ros2"
    raise InputError(path, "not a bag (.bag, .db3, .mcap or a ROS2 bag folder)")


def _score_colour(name: str) -> int:
    n = name.lower()
    score = 0
    for word, pts in (("rgb", 4), ("color", 4), ("colour", 4), ("image_raw", 1), ("rect", 1)):
        if word in n:
            score += pts
    for word in ("ir", "infra", "mono", "mask", "label", "segment"):
        if f"/{word}" in n or n.startswith(word):
            score -= 5
    return score


def _score_depth(name: str, msgtype: str) -> int:
    n = name.lower()
    score = 0
    if "registered" in n or "aligned" in n:
        score += 3
    if msgtype == COMPRESSED and n.endswith("compresseddepth"):
        score += 2
    if msgtype == IMAGE:
        score += 1  # raw is cheaper to decode than compressed
    return score


class BagSource(Source):
    def __init__(self, path: Path, config: SlamConfig) -> None:
        from rosbags.highlevel import AnyReader

        self.path = Path(path)
        self._config = config
        self._paths, self.format = _bag_paths(self.path)
        self._ros1 = self.format == "ros1"
        self._problems: list[str] = []
        self.skipped_frames = 0  # frames lost to messages that do not decode
        self._read_problems: list[str] = []  # met while iterating (reset by each iteration)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                reader = AnyReader(self._paths)
                reader.open()
        except Exception as exc:  # rosbags raises several types for damaged files
            raise InputError(self.path, f"cannot be opened as a {self.format} bag ({_short(exc)})") from None
        self._reader_cls = AnyReader
        try:
            topics: dict[str, _Topic] = {}
            for c in reader.connections:
                t = topics.setdefault(c.topic, _Topic(c.topic, c.msgtype, 0))
                t.count += c.msgcount
            self._topics = topics
            self.rgb_topic = self._pick_colour(config.source.rgb_topic)
            self.depth_topic = self._pick_depth(config.source.depth_topic)
            # ROS drivers name registered depth so (openni `depth_registered`, realsense `aligned_depth_to_color`)
            self.depth_registered = any(w in self.depth_topic.lower() for w in ("registered", "aligned"))
            self.info_topic = self._pick_info(config.source.info_topic)
            self.depth_info_topic = None if self.depth_registered else self._pick_depth_info()
            self.gt_topic = next(
                (t.name for t in topics.values() if t.msgtype in POSE_TYPES and any(w in t.name.lower() for w in ("ground", "truth", "gt", "vicon", "mocap"))),
                None,
            )
            self._camera, self._camera_origin = self._read_camera(reader)
            self._scan_stamps(reader)
        finally:
            reader.close()
        self._validate_first_pair()

    # --- topic selection ------------------------------------------------------------------

    def _listing(self) -> str:
        return ", ".join(f"{t.name} [{t.msgtype.split('/')[-1]}]" for t in self._topics.values()) or "none"

    def _pick(self, override: str | None, kinds: tuple[str, ...], what: str) -> _Topic | None:
        if override:
            t = self._topics.get(override)
            if t is None:
                raise InputError(self.path, f"has no topic {override} (topics: {self._listing()})")
            if t.msgtype not in kinds:
                raise InputError(self.path, f"topic {override} is {t.msgtype}, a {what} topic must be {' or '.join(kinds)}")
            return t
        return None

    def _pick_colour(self, override: str | None) -> str:
        t = self._pick(override, (IMAGE, COMPRESSED), "colour")
        if t:
            return t.name
        cands = [t for t in self._topics.values() if t.msgtype in (IMAGE, COMPRESSED) and "depth" not in t.name.lower()]
        cands = [t for t in cands if _score_colour(t.name) > -5]
        if not cands:
            raise InputError(self.path, f"has no colour image topic (topics: {self._listing()})")
        return max(cands, key=lambda t: (_score_colour(t.name), t.msgtype == IMAGE, t.count)).name

    def _pick_depth(self, override: str | None) -> str:
        t = self._pick(override, (IMAGE, COMPRESSED), "depth")
        if t:
            return t.name
        cands = [t for t in self._topics.values() if t.msgtype in (IMAGE, COMPRESSED) and "depth" in t.name.lower()]
        if not cands:
            raise InputError(self.path, f"has no depth image topic (topics: {self._listing()})")
        return max(cands, key=lambda t: (_score_depth(t.name, t.msgtype), t.count)).name

    def _pick_info(self, override: str | None) -> str | None:
        t = self._pick(override, (INFO,), "camera_info")
        if t:
            return t.name
        cands = [t.name for t in self._topics.values() if t.msgtype == INFO]
        if not cands:
            return None
        rgb_ns = self.rgb_topic.rsplit("/", 1)[0]

        def shared_prefix(name: str) -> int:
            n = 0
            for a, b in zip(name, rgb_ns):
                if a != b:
                    break
                n += 1
            return n

        return max(cands, key=shared_prefix)

    def _pick_depth_info(self) -> str | None:
        """The depth camera's own CameraInfo beside unregistered depth (openni:
        /camera/depth/image_raw with /camera/depth/camera_info), when it is not the colour one."""
        name = self.depth_topic
        for tail in ("/compressedDepth", "/compressed"):
            if name.endswith(tail):
                name = name[: -len(tail)]
        topic = name.rsplit("/", 1)[0] + "/camera_info"
        t = self._topics.get(topic)
        return topic if t is not None and t.msgtype == INFO and topic != self.info_topic else None

    # --- camera and stamps ------------------------------------------------------------------

    def _conns(self, reader, *topics: str | None):
        wanted = {t for t in topics if t}
        return [c for c in reader.connections if c.topic in wanted]

    def _read_info(self, reader, topic: str) -> CameraIntrinsics | None:
        try:
            for conn, _, raw in reader.messages(connections=self._conns(reader, topic)):
                return camera_from_info(reader.deserialize(raw, conn.msgtype))
        except MessageError as exc:
            raise InputError(self.path, f"{topic}: {exc}") from None
        except Exception as exc:
            raise InputError(self.path, f"{topic}: CameraInfo cannot be read ({_short(exc)})") from None
        return None

    def _read_camera(self, reader) -> tuple[CameraIntrinsics, str]:
        """The camera depth is lifted with: the depth CameraInfo where the bag has one beside
        unregistered depth (the colour CameraInfo is then `colour_camera`), else the colour one."""
        colour = self._read_info(reader, self.info_topic) if self.info_topic else None
        if colour is not None and self.depth_info_topic:
            depth = self._read_info(reader, self.depth_info_topic)
            if depth is not None:
                self._colour_camera = colour
                self._colour_camera_origin = f"camera_info {self.info_topic}"
                return depth, f"camera_info {self.depth_info_topic}"
        if colour is not None:
            return colour, f"camera_info {self.info_topic}"
        if self._config.camera is not None:
            return self._config.camera.intrinsics(), "config"
        raise InputError(
            self.path,
            "no intrinsics: no CameraInfo topic and no camera in the configuration (give --config FILE with a camera: section)",
        )

    def _scan_stamps(self, reader) -> None:
        """First pass: header stamps of colour and depth messages (and ground truth), no decoding."""
        rgb_stamps: list[float] = []
        depth_stamps: list[float] = []
        gt_stamps: list[float] = []
        gt_poses: list[np.ndarray] = []
        conns = self._conns(reader, self.rgb_topic, self.depth_topic, self.gt_topic)
        self._damaged_at: int | None = None  # messages (of the two image topics) readable before damage
        n_images = 0
        try:
            for conn, _, raw in reader.messages(connections=conns):
                if conn.topic == self.gt_topic:
                    stamp, T = _pose_from_msg(reader.deserialize(raw, conn.msgtype))
                    gt_stamps.append(stamp)
                    gt_poses.append(T)
                    continue
                stamp = header_stamp_from_raw(raw, self._ros1)
                (rgb_stamps if conn.topic == self.rgb_topic else depth_stamps).append(stamp)
                n_images += 1
        except Exception as exc:
            self._damaged_at = n_images
            self._problems.append(
                f"bag is damaged after {len(rgb_stamps)} colour and {len(depth_stamps)} depth messages ({_short(exc)}); frames before the damage are used"
            )
        if not rgb_stamps:
            raise InputError(self.path, f"colour topic {self.rgb_topic} holds no readable message")
        if not depth_stamps:
            raise InputError(self.path, f"depth topic {self.depth_topic} holds no readable message")
        pairs = associate_stamps(np.array(rgb_stamps), np.array(depth_stamps), self._config.source.sync_tolerance_s)
        self.unpaired_rgb = len(rgb_stamps) - len(pairs)
        self.unpaired_depth = len(depth_stamps) - len(pairs)
        if not pairs:
            raise InputError(
                self.path,
                f"no colour message on {self.rgb_topic} has a depth message on {self.depth_topic} within {self._config.source.sync_tolerance_s} s",
            )
        if self.unpaired_rgb or self.unpaired_depth:
            self._problems.append(
                f"{self.unpaired_rgb} colour and {self.unpaired_depth} depth messages had no partner within {self._config.source.sync_tolerance_s} s and were not used"
            )
        pairs = select_frames(pairs, self._config.source, self.path)
        self._pairs = pairs
        self._rgb_stamps = np.array(rgb_stamps)
        self._depth_stamps = np.array(depth_stamps)
        self._gt = None
        if gt_stamps:
            order = np.argsort(gt_stamps, kind="stable")
            self._gt = Trajectory(np.array(gt_stamps)[order], np.array(gt_poses)[order])

    def _validate_first_pair(self) -> None:
        """Decode the first pair now, so wrong encodings or sizes fail before any output is written."""
        for frame in self._frames(limit=1, record_damage=False):
            check_frame_shapes(self.path, frame.rgb, frame.depth_m, self._camera)

    # --- decoding -------------------------------------------------------------------------------

    def _decode_rgb(self, msg, msgtype: str) -> np.ndarray:
        return decode_compressed_colour(msg) if msgtype == COMPRESSED else decode_colour_image(msg)

    def _decode_depth(self, msg, msgtype: str) -> np.ndarray:
        return decode_compressed_depth(msg) if msgtype == COMPRESSED else decode_depth_image(msg)

    def _decode(self, reader, raw: bytes, msgtype: str, topic: str, ordinal: int, decode, record_damage: bool):
        """One message to an image; a message that does not decode is an InputError while
        validating, else a skipped frame (None)."""
        try:
            return decode(reader.deserialize(raw, msgtype), msgtype)
        except Exception as exc:
            if not record_damage:
                raise InputError(self.path, f"{topic}: {_short(exc)}") from None
            self._skip(f"{topic} message {ordinal}", exc)
            return None

    def _frames(self, limit: int | None = None, record_damage: bool = True) -> Iterator[RGBDFrame]:
        pairs = self._pairs[:limit] if limit else self._pairs
        want_rgb = {i: k for k, (i, _) in enumerate(pairs)}  # colour ordinal -> frame index
        want_depth = {j: k for k, (_, j) in enumerate(pairs)}
        pending_rgb: dict[int, tuple[bytes, str]] = {}
        pending_depth: dict[int, tuple[bytes, str]] = {}
        next_out = 0  # position in `pairs`
        emitted = 0  # frames yielded (skipped frames leave no gap in RGBDFrame.index)
        n_rgb = n_depth = 0
        if record_damage:
            self._read_problems = []
            self.skipped_frames = 0
        reader = self._reader_cls(self._paths)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            reader.open()
        try:
            conns = self._conns(reader, self.rgb_topic, self.depth_topic)
            messages = reader.messages(connections=conns)
            while next_out < len(pairs):
                try:
                    conn, _, raw = next(messages)
                except StopIteration:
                    break
                except Exception as exc:
                    if record_damage and self._damaged_at is None:
                        self._read_problems.append(f"bag is damaged after frame {next_out} ({_short(exc)}); the frames before were used")
                    return
                if conn.topic == self.rgb_topic:
                    k = want_rgb.get(n_rgb)
                    n_rgb += 1
                    if k is not None:
                        pending_rgb[k] = (raw, conn.msgtype)
                else:
                    k = want_depth.get(n_depth)
                    n_depth += 1
                    if k is not None:
                        pending_depth[k] = (raw, conn.msgtype)
                # Emit frames in order as soon as both halves have arrived.
                while next_out in pending_rgb and next_out in pending_depth:
                    raw_rgb, t_rgb = pending_rgb.pop(next_out)
                    raw_depth, t_depth = pending_depth.pop(next_out)
                    i, j = pairs[next_out]
                    rgb = self._decode(reader, raw_rgb, t_rgb, self.rgb_topic, i, self._decode_rgb, record_damage)
                    depth = None
                    if rgb is not None:
                        depth = self._decode(reader, raw_depth, t_depth, self.depth_topic, j, self._decode_depth, record_damage)
                    if rgb is None or depth is None:  # skipped and counted: the run goes on
                        next_out += 1
                        continue
                    if rgb.shape[:2] != depth.shape or rgb.shape[:2] != (self._camera.height, self._camera.width):
                        check_frame_shapes(self.path, rgb, depth, self._camera)
                    yield RGBDFrame(emitted, float(self._rgb_stamps[i]), rgb, depth, self._camera)
                    emitted += 1
                    next_out += 1
        finally:
            reader.close()

    def _skip(self, what: str, exc: Exception) -> None:
        """A message that does not decode costs its frame, not the run: count it, keep going."""
        self.skipped_frames += 1
        text = f"{what} cannot be decoded ({_short(exc)}); frame skipped"
        if self.skipped_frames <= 5:
            self._read_problems.append(text)
        elif self.skipped_frames == 6:
            self._read_problems.append("more undecodable messages follow; see skipped_frames")

    # --- Source interface -----------------------------------------------------------------------

    @property
    def problems(self) -> list[str]:
        return self._problems + self._read_problems

    def __len__(self) -> int:
        return len(self._pairs)

    @property
    def stamps_s(self) -> np.ndarray:
        return self._rgb_stamps[[i for i, _ in self._pairs]]

    def __iter__(self) -> Iterator[RGBDFrame]:
        return self._frames()

    def info(self) -> SourceInfo:
        depth_t = self._topics[self.depth_topic]
        rgb_t = self._topics[self.rgb_topic]
        if depth_t.msgtype == COMPRESSED:
            depth_enc = "CompressedImage (compressedDepth / PNG), millimetres"
        else:
            depth_enc = "Image " + self._depth_encoding_name()
        used = {self.rgb_topic, self.depth_topic, self.info_topic, self.depth_info_topic, self.gt_topic}
        stamps = self.stamps_s
        return SourceInfo(
            path=str(self.path),
            format=self.format,
            frame_count=len(self),
            camera=self._camera,
            camera_origin=self._camera_origin,
            colour_camera=self.colour_camera,
            colour_camera_origin=self._colour_camera_origin,
            depth_encoding=depth_enc,
            duration_s=float(stamps[-1] - stamps[0]),
            has_ground_truth=self._gt is not None,
            rgb_topic=f"{self.rgb_topic} ({rgb_t.msgtype.split('/')[-1]})",
            depth_topic=f"{self.depth_topic} ({depth_t.msgtype.split('/')[-1]})",
            info_topic=self.info_topic,
            other_topics=tuple(sorted(t for t in self._topics if t not in used)),
            unpaired_rgb=self.unpaired_rgb,
            unpaired_depth=self.unpaired_depth,
        )

    def _depth_encoding_name(self) -> str:
        reader = self._reader_cls(self._paths)
        reader.open()
        try:
            for conn, _, raw in reader.messages(connections=self._conns(reader, self.depth_topic)):
                enc = reader.deserialize(raw, conn.msgtype).encoding
                return {"16UC1": "16UC1, millimetres", "32FC1": "32FC1, metres"}.get(enc, enc)
        finally:
            reader.close()
        return "unknown"


def _pose_from_msg(msg) -> tuple[float, np.ndarray]:
    from slam.trajectory import tum_row_to_pose

    stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
    if hasattr(msg, "pose") and hasattr(msg.pose, "pose"):  # Odometry
        p = msg.pose.pose
        pos, q = p.position, p.orientation
    elif hasattr(msg, "pose"):
        pos, q = msg.pose.position, msg.pose.orientation
    else:  # TransformStamped
        pos, q = msg.transform.translation, msg.transform.rotation
    return stamp, tum_row_to_pose(np.array([pos.x, pos.y, pos.z, q.x, q.y, q.z, q.w]))


def _short(exc: BaseException) -> str:
    text = " ".join(str(exc).split()) or exc.__class__.__name__
    return text if len(text) <= 160 else text[:157] + "..."
