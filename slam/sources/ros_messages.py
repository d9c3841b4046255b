"""Decoding and encoding of ROS image messages (sensor_msgs Image, CompressedImage, the
compressedDepth transport, CameraInfo) to and from numpy, independent of the bag format.

Decoders raise `MessageError` (a ValueError) for anything they cannot turn into a valid image,
so callers can name the topic and stamp in their error message."""

from __future__ import annotations

import struct

import cv2
import numpy as np

from slam.types import CameraIntrinsics


class MessageError(ValueError):
    """A message that cannot be decoded (unsupported encoding, wrong size, corrupt payload)."""


COLOUR_ENCODINGS = ("rgb8", "bgr8", "mono8", "rgba8", "bgra8")
DEPTH_ENCODINGS = ("16UC1", "mono16", "32FC1")

# compressed_depth_image_transport: struct ConfigHeader { int32 format; float depthParam[2]; }
_CONFIG_HEADER = struct.Struct("<iff")
_FORMAT_INV_DEPTH, _FORMAT_PNG, _FORMAT_RVL = 0, 1, 2


def _image_array(msg, channels: int, dtype: np.dtype) -> np.ndarray:
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    data = np.asarray(msg.data, dtype=np.uint8)
    itemsize = np.dtype(dtype).itemsize
    row_bytes = w * channels * itemsize
    if h <= 0 or w <= 0:
        raise MessageError(f"image has size {w}x{h}")
    if step < row_bytes or data.size < step * (h - 1) + row_bytes:
        raise MessageError(f"image data holds {data.size} bytes, {w}x{h} {msg.encoding} with step {step} needs {step * h}")
    rows = np.lib.stride_tricks.as_strided(data, shape=(h, row_bytes), strides=(step, 1))
    dt = np.dtype(dtype).newbyteorder(">" if msg.is_bigendian else "<")
    arr = np.ascontiguousarray(rows).view(dt).reshape(h, w, channels) if channels > 1 else np.ascontiguousarray(rows).view(dt).reshape(h, w)
    return arr.astype(np.dtype(dtype).newbyteorder("="), copy=False)


def decode_colour_image(msg) -> np.ndarray:
    """sensor_msgs/Image (rgb8, bgr8, mono8, rgba8, bgra8) -> HxWx3 uint8 RGB."""
    enc = str(msg.encoding).lower()
    if enc == "rgb8":
        return _image_array(msg, 3, np.uint8)
    if enc == "bgr8":
        return np.ascontiguousarray(_image_array(msg, 3, np.uint8)[:, :, ::-1])
    if enc == "mono8":
        return np.repeat(_image_array(msg, 1, np.uint8)[:, :, None], 3, axis=2)
    if enc == "rgba8":
        return np.ascontiguousarray(_image_array(msg, 4, np.uint8)[:, :, :3])
    if enc == "bgra8":
        return np.ascontiguousarray(_image_array(msg, 4, np.uint8)[:, :, 2::-1])
    raise MessageError(f"unsupported colour encoding '{msg.encoding}' (supported: {', '.join(COLOUR_ENCODINGS)})")


def decode_depth_image(msg) -> np.ndarray:
    """sensor_msgs/Image 16UC1 (mm, 0 invalid) or 32FC1 (m, NaN invalid) -> HxW float32 m, 0 = none."""
    enc = str(msg.encoding)
    if enc.upper() in ("16UC1", "MONO16"):
        return _image_array(msg, 1, np.uint16).astype(np.float32) * np.float32(0.001)
    if enc.upper() == "32FC1":
        depth = _image_array(msg, 1, np.float32).copy()
        depth[~np.isfinite(depth) | (depth < 0)] = 0.0
        return depth
    raise MessageError(f"unsupported depth encoding '{msg.encoding}' (supported: 16UC1 in mm, 32FC1 in m)")


def _imdecode(buf: np.ndarray, flags: int) -> np.ndarray | None:
    """cv2.imdecode that answers None for empty or garbage buffers instead of raising."""
    if buf.size == 0:
        return None
    try:
        return cv2.imdecode(buf, flags)
    except cv2.error:
        return None


def decode_compressed_colour(msg) -> np.ndarray:
    """sensor_msgs/CompressedImage (jpeg or png) -> HxWx3 uint8 RGB."""
    data = np.asarray(msg.data, dtype=np.uint8)
    img = _imdecode(data, cv2.IMREAD_COLOR)
    if img is None or img.ndim != 3:
        raise MessageError(f"compressed colour image (format '{msg.format}') does not decode")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def is_compressed_depth(msg_format: str) -> bool:
    return "compresseddepth" in str(msg_format).lower()


def decode_compressed_depth(msg) -> np.ndarray:
    """CompressedImage of the compressedDepth transport (12-byte config header, then PNG) or a
    plain 16-bit PNG -> HxW float32 metres, 0 = none."""
    fmt = str(msg.format)
    data = np.asarray(msg.data, dtype=np.uint8).tobytes()
    if is_compressed_depth(fmt):
        if len(data) <= _CONFIG_HEADER.size:
            raise MessageError(f"compressedDepth message of {len(data)} bytes has no image behind its header")
        kind, quant_a, quant_b = _CONFIG_HEADER.unpack_from(data, 0)
        if kind == _FORMAT_RVL or "rvl" in fmt.lower():
            raise MessageError("compressedDepth RVL encoding is not supported (use png)")
        payload = np.frombuffer(data, dtype=np.uint8, offset=_CONFIG_HEADER.size)
    else:
        kind, quant_a, quant_b = _FORMAT_PNG, 0.0, 0.0
        payload = np.frombuffer(data, dtype=np.uint8)
    img = _imdecode(payload, cv2.IMREAD_UNCHANGED)
    if img is None:
        raise MessageError(f"compressed depth image (format '{fmt}') does not decode")
    if img.ndim != 2:
        raise MessageError(f"compressed depth image has {img.shape[2]} channels, expected 1")
    depth_enc = fmt.split(";")[0].strip().upper()
    if depth_enc == "32FC1":
        # Inverse-depth quantisation: depth = quant_a / (value - quant_b), value 0 = invalid.
        if img.dtype != np.uint16 or quant_a == 0:
            raise MessageError("32FC1 compressedDepth needs a 16-bit PNG and quantisation parameters")
        value = img.astype(np.float32)
        with np.errstate(divide="ignore", invalid="ignore"):
            depth = np.where(value > 0, quant_a / (value - quant_b), 0.0).astype(np.float32)
        depth[~np.isfinite(depth) | (depth < 0)] = 0.0
        return depth
    if img.dtype != np.uint16:
        raise MessageError(f"compressed depth image is {img.dtype}, expected a 16-bit PNG in millimetres")
    return img.astype(np.float32) * np.float32(0.001)


def camera_from_info(msg) -> CameraIntrinsics:
    """sensor_msgs/CameraInfo (ROS1 `K` or ROS2 `k`) -> CameraIntrinsics."""
    K = getattr(msg, "k", None)
    if K is None:
        K = getattr(msg, "K", None)
    K = np.asarray(K, dtype=np.float64).reshape(-1)
    if K.size != 9 or not np.all(np.isfinite(K)) or K[0] <= 0 or K[4] <= 0:
        raise MessageError(f"CameraInfo K is not a valid 3x3 matrix: {K.tolist()}")
    if int(msg.width) <= 0 or int(msg.height) <= 0:
        raise MessageError(f"CameraInfo has size {msg.width}x{msg.height}")
    return CameraIntrinsics(float(K[0]), float(K[4]), float(K[2]), float(K[5]), int(msg.width), int(msg.height))


# --- encoding (for the bag writer) -----------------------------------------------------------


def encode_compressed_depth_png(depth_mm: np.ndarray) -> bytes:
    """uint16 mm -> compressedDepth payload: 12-byte config header (PNG) + 16-bit PNG."""
    ok, png = cv2.imencode(".png", depth_mm)
    if not ok:
        raise MessageError("PNG encoding of depth failed")
    return _CONFIG_HEADER.pack(_FORMAT_PNG, 0.0, 0.0) + png.tobytes()


def encode_colour(rgb: np.ndarray, fmt: str, jpeg_quality: int = 95) -> bytes:
    """HxWx3 RGB -> JPEG or PNG bytes (stored BGR, as image_transport does)."""
    bgr = cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)
    if fmt == "jpeg":
        ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, jpeg_quality])
    elif fmt == "png":
        ok, buf = cv2.imencode(".png", bgr)
    else:
        raise ValueError(f"colour format must be jpeg or png, got {fmt}")
    if not ok:
        raise MessageError(f"{fmt} encoding failed")
    return buf.tobytes()


def header_stamp_from_raw(raw: bytes | memoryview, ros1: bool) -> float:
    """The header stamp (s) of a serialised message whose first field is a std_msgs/Header,
    read without deserialising the payload. ROS1: seq u32, sec u32, nsec u32. CDR: 4-byte
    encapsulation, sec i32, nanosec u32 (little or big endian by the encapsulation id)."""
    if len(raw) < 12:
        raise MessageError(f"message of {len(raw)} bytes is too short for a header")
    if ros1:
        sec, nsec = struct.unpack_from("<II", raw, 4)
    else:
        little = raw[1] & 1
        sec, nsec = struct.unpack_from("<iI" if little else ">iI", raw, 4)
    if nsec >= 1_000_000_000:
        raise MessageError(f"header stamp has nanoseconds {nsec} >= 1e9")
    return sec + nsec * 1e-9
