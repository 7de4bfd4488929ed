"""Images: ``sensor_msgs`` Image to and from arrays, CompressedImage, encoded image sizes."""

from __future__ import annotations

import struct
from typing import Any

import numpy as np

from shared.ros.codec import COMPRESSED_IMAGE, IMAGE, RosCodec

_CHANNELS = {"rgb8": 3, "bgr8": 3, "rgba8": 4, "bgra8": 4, "mono8": 1, "16UC1": 1, "32FC1": 1}
_DTYPES: dict[str, np.dtype[Any]] = {"16UC1": np.dtype("<u2"), "32FC1": np.dtype("<f4")}


def image_to_array(image: Any) -> np.ndarray:
    """Return an Image's pixels: H×W×3 uint8 RGB for colour, H×W metres (float32) for depth.

    Depth in 16UC1 is millimetres; 0 stays 0 (invalid). Raises ``ValueError`` on an encoding we
    do not read or on data that does not fit its declared size.
    """
    encoding = str(image.encoding)
    if encoding not in _CHANNELS:
        raise ValueError(f"unsupported image encoding {encoding!r}")
    height, width, step = int(image.height), int(image.width), int(image.step)
    dtype: np.dtype[Any] = _DTYPES.get(encoding, np.dtype(np.uint8))
    if image.is_bigendian:
        dtype = dtype.newbyteorder(">")
    channels = _CHANNELS[encoding]
    row_bytes = width * channels * dtype.itemsize
    data = np.asarray(image.data, dtype=np.uint8)
    if height <= 0 or width <= 0 or step < row_bytes or data.size < step * height:
        raise ValueError(
            f"image data of {data.size} bytes does not fit {width}x{height} {encoding} step {step}"
        )
    rows = data[: step * height].reshape(height, step)[:, :row_bytes]
    pixels = np.ascontiguousarray(rows).view(dtype).reshape(height, width, channels)
    if encoding == "16UC1":
        return np.asarray(pixels[:, :, 0], dtype=np.float32) / np.float32(1000.0)
    if encoding == "32FC1":
        return np.asarray(pixels[:, :, 0], dtype=np.float32)
    if encoding == "mono8":
        return np.repeat(pixels, 3, axis=2)
    if encoding.startswith("bgr"):
        pixels = pixels[:, :, 2::-1]
    return np.ascontiguousarray(pixels[:, :, :3])


def pixel_size(encoding: str) -> int:
    """Return the bytes per pixel of an Image ``encoding`` (``ValueError`` if we do not read it)."""
    if encoding not in _CHANNELS:
        raise ValueError(f"unsupported image encoding {encoding!r}")
    return _CHANNELS[encoding] * _DTYPES.get(encoding, np.dtype(np.uint8)).itemsize


def compressed_image(
    codec: RosCodec, data: bytes, fmt: str, stamp: dict[str, int], frame_id: str
) -> Any:
    """Build a CompressedImage (``fmt`` as image_transport writes it, e.g. ``rgb8; jpeg …``)."""
    return codec.build(
        COMPRESSED_IMAGE,
        {
            "header": {"stamp": stamp, "frame_id": frame_id},
            "format": fmt,
            "data": np.frombuffer(data, dtype=np.uint8),
        },
    )


def check_colour_format(fmt: str) -> None:
    """Raise ``ValueError`` if a CompressedImage ``format`` says it holds depth, not colour.

    image_transport writes ``"<source encoding>; <codec> compressed <encoding>"`` (plugin
    ``compressed``) or ``"<source encoding>; compressedDepth <codec>"``; a bare ``jpeg`` or
    ``png`` names no source and passes.
    """
    source = fmt.split(";", 1)[0].strip() if ";" in fmt else ""
    if "compresseddepth" in fmt.lower() or source in _DEPTH_SOURCES:
        raise ValueError(f"format {fmt!r} is a depth image; the VLM needs the colour image")


_DEPTH_SOURCES = frozenset({"16UC1", "32FC1", "mono16", "16SC1", "32SC1", "64FC1"})
_JPEG_FRAME_MARKERS = frozenset(range(0xC0, 0xD0)) - {0xC4, 0xC8, 0xCC}
"""SOF0–SOF15: the markers whose segment gives the image size (not DHT, JPG or DAC)."""


def encoded_size(data: bytes | memoryview) -> tuple[str, int, int]:
    """Return ``("jpeg" | "png", width, height)`` of an encoded image, from its header only.

    Raises ``ValueError`` on anything else, or on a header that names no size.
    """
    view = memoryview(data).cast("B")
    if bytes(view[:8]) == b"\x89PNG\r\n\x1a\n":
        if len(view) < 24 or bytes(view[12:16]) != b"IHDR":
            raise ValueError("a PNG without its IHDR header")
        width, height = struct.unpack_from(">II", view, 16)
        if width == 0 or height == 0:
            raise ValueError(f"a PNG of {width}x{height} pixels")
        return "png", width, height
    if bytes(view[:2]) != b"\xff\xd8":
        raise ValueError(f"neither JPEG nor PNG (starts {bytes(view[:4]).hex()})")
    at = 2
    while at + 4 <= len(view):
        if view[at] != 0xFF:
            raise ValueError(f"a JPEG with a broken marker at byte {at}")
        marker = view[at + 1]
        if marker == 0xFF:  # fill byte
            at += 1
            continue
        if marker in (0x01, *range(0xD0, 0xD8)):  # TEM and RSTn stand alone
            at += 2
            continue
        (length,) = struct.unpack_from(">H", view, at + 2)
        if marker in _JPEG_FRAME_MARKERS:
            if at + 9 > len(view):
                break
            height, width = struct.unpack_from(">HH", view, at + 5)
            if width == 0 or height == 0:
                raise ValueError(f"a JPEG of {width}x{height} pixels")
            return "jpeg", width, height
        if marker in (0xD9, 0xDA):  # end of image, or scan data before any frame header
            break
        at += 2 + length
    raise ValueError("a JPEG without a frame header")


def rgb_image(codec: RosCodec, pixels: np.ndarray, stamp: dict[str, int], frame_id: str) -> Any:
    """Build an ``rgb8`` Image from an H×W×3 uint8 array."""
    height, width, _ = pixels.shape
    return codec.build(
        IMAGE,
        {
            "header": {"stamp": stamp, "frame_id": frame_id},
            "height": height,
            "width": width,
            "encoding": "rgb8",
            "is_bigendian": 0,
            "step": width * 3,
            "data": np.ascontiguousarray(pixels, dtype=np.uint8).reshape(-1),
        },
    )


def depth_image(
    codec: RosCodec, depth_m: np.ndarray, stamp: dict[str, int], frame_id: str, encoding: str
) -> Any:
    """Build a depth Image (``16UC1`` mm or ``32FC1`` m) from an H×W array of metres (0 = none)."""
    height, width = depth_m.shape
    if encoding == "16UC1":
        mm = np.clip(np.nan_to_num(depth_m, nan=0.0, posinf=0.0) * 1000.0, 0, 65535)
        raw = np.round(mm).astype("<u2")
    elif encoding == "32FC1":
        raw = depth_m.astype("<f4")
    else:
        raise ValueError(f"unsupported depth encoding {encoding!r}")
    return codec.build(
        IMAGE,
        {
            "header": {"stamp": stamp, "frame_id": frame_id},
            "height": height,
            "width": width,
            "encoding": encoding,
            "is_bigendian": 0,
            "step": width * raw.itemsize,
            "data": raw.reshape(-1).view(np.uint8),
        },
    )
