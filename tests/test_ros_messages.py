"""Image message decoders: exact round trips, and random or truncated bytes always end in a
MessageError (never a crash or a hang)."""

from __future__ import annotations

import struct
from types import SimpleNamespace

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from slam.sources.ros_messages import (
    MessageError,
    camera_from_info,
    decode_colour_image,
    decode_compressed_colour,
    decode_compressed_depth,
    decode_depth_image,
    encode_compressed_depth_png,
    header_stamp_from_raw,
)


def _img(arr: np.ndarray, encoding: str, step: int | None = None, big: int = 0):
    h, w = arr.shape[:2]
    data = np.ascontiguousarray(arr).view(np.uint8).reshape(-1)
    return SimpleNamespace(height=h, width=w, encoding=encoding, is_bigendian=big, step=step or data.size // h, data=data)


def test_colour_encodings_round_trip():
    rgb = np.random.default_rng(1).integers(0, 256, (5, 7, 3), dtype=np.uint8)
    np.testing.assert_array_equal(decode_colour_image(_img(rgb, "rgb8")), rgb)
    np.testing.assert_array_equal(decode_colour_image(_img(rgb[:, :, ::-1], "bgr8")), rgb)
    grey = rgb[:, :, 0]
    np.testing.assert_array_equal(decode_colour_image(_img(grey, "mono8"))[:, :, 2], grey)


def test_padded_rows_and_big_endian_depth():
    mm = np.arange(12, dtype=np.uint16).reshape(3, 4) * 250
    padded = np.zeros((3, 12), dtype=np.uint8)
    padded[:, :8] = mm.view(np.uint8)
    msg = SimpleNamespace(height=3, width=4, encoding="16UC1", is_bigendian=0, step=12, data=padded.reshape(-1))
    np.testing.assert_allclose(decode_depth_image(msg), mm / 1000.0, rtol=1e-6)
    big = _img(mm.astype(">u2"), "16UC1", big=1)
    np.testing.assert_allclose(decode_depth_image(big), mm / 1000.0, rtol=1e-6)


def test_compressed_depth_png_round_trip_and_32fc1_inverse_depth():
    mm = np.random.default_rng(2).integers(0, 6000, (6, 9), dtype=np.uint16)
    payload = encode_compressed_depth_png(mm)
    msg = SimpleNamespace(format="16UC1; compressedDepth png", data=np.frombuffer(payload, np.uint8))
    np.testing.assert_array_equal(np.rint(decode_compressed_depth(msg) * 1000).astype(np.uint16), mm)
    # 32FC1: value = quant_a / depth + quant_b (image_transport's inverse-depth quantisation)
    depth = np.array([[0.5, 1.0], [2.0, 0.0]], dtype=np.float32)
    qa = 100.0 * (100.0 + 1.0)  # depth_quantization 100, depth_max 10 m (the transport's defaults)
    qb = 1.0 - qa / 10.0
    q = np.rint(np.where(depth > 0, qa / np.where(depth > 0, depth, 1) + qb, 0)).astype(np.uint16)
    ok, png = cv2.imencode(".png", q)
    msg = SimpleNamespace(format="32FC1; compressedDepth png", data=np.frombuffer(struct.pack("<iff", 0, qa, qb) + png.tobytes(), np.uint8))
    np.testing.assert_allclose(decode_compressed_depth(msg), depth, rtol=1e-3)


def test_camera_info_ros1_and_ros2_names():
    k = [500.0, 0, 320, 0, 510.0, 240, 0, 0, 1]
    assert camera_from_info(SimpleNamespace(k=k, width=640, height=480)).fy == 510.0
    assert camera_from_info(SimpleNamespace(K=k, width=640, height=480)).cx == 320.0
    with pytest.raises(MessageError):
        camera_from_info(SimpleNamespace(k=[0.0] * 9, width=640, height=480))


def test_header_stamp_from_raw():
    raw1 = struct.pack("<III", 7, 12, 500_000_000) + b"\x00" * 8
    assert header_stamp_from_raw(raw1, ros1=True) == pytest.approx(12.5)
    raw2 = b"\x00\x01\x00\x00" + struct.pack("<iI", 3, 250_000_000)
    assert header_stamp_from_raw(raw2, ros1=False) == pytest.approx(3.25)
    with pytest.raises(MessageError):
        header_stamp_from_raw(b"\x00" * 5, ros1=True)


@settings(max_examples=150, deadline=None)
@given(st.binary(max_size=400), st.sampled_from(["16UC1; compressedDepth png", "32FC1; compressedDepth", "png", "jpeg"]))
def test_random_compressed_bytes_end_in_message_error(data, fmt):
    msg = SimpleNamespace(format=fmt, data=np.frombuffer(data, np.uint8))
    for decode in (decode_compressed_depth, decode_compressed_colour):
        try:
            out = decode(msg)
        except MessageError:
            continue
        assert isinstance(out, np.ndarray)


@settings(max_examples=150, deadline=None)
@given(st.integers(0, 40), st.integers(0, 40), st.integers(0, 200), st.binary(max_size=600),
       st.sampled_from(["rgb8", "bgr8", "mono8", "16UC1", "32FC1", "yuv422", ""]))
def test_random_raw_images_end_in_message_error(h, w, step, data, enc):
    msg = SimpleNamespace(height=h, width=w, encoding=enc, is_bigendian=0, step=step, data=np.frombuffer(data, np.uint8))
    for decode in (decode_colour_image, decode_depth_image):
        try:
            out = decode(msg)
        except MessageError:
            continue
        assert out.shape[:2] == (h, w)


@settings(max_examples=100, deadline=None)
@given(st.binary(min_size=0, max_size=64), st.booleans())
def test_truncated_headers(data, ros1):
    try:
        stamp = header_stamp_from_raw(data, ros1)
    except MessageError:
        return
    assert np.isfinite(stamp)
