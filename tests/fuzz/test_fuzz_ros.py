"""CDR from the robot side against every reader langnav has: a value or a ValueError.

Valid payloads are built from random field values of each type (both byte orders) and must
round-trip byte for byte; hypothesis then cuts, flips, lengthens, re-heads and mistypes them.
The hand-written readers (``read_tf``, ``read_goal_statuses``, ``crop_image``) must agree with
rosbags on whatever it reads. No reader may allocate much more than the payload it was given,
whatever size the payload announces.
"""

from __future__ import annotations

import io
import math
import struct
import tracemalloc
from collections.abc import Callable
from functools import partial
from typing import Any

import numpy as np
import pytest
from hypothesis import event, example, given, settings
from hypothesis import strategies as st
from PIL import Image as PilImage
from pydantic import BaseModel

from coordinator.core.frames import (
    COLOR_ENCODINGS,
    DEPTH_ENCODINGS,
    depth_for_box,
    read_compressed,
    read_image,
)
from coordinator.core.tf import TfBuffer, TfError
from grounding.adapters.maps import read_grid
from navigator.core.goals import progress_from_feedback
from navigator.core.results import result_from_response
from navigator.core.status import cancel_reply_from_response
from shared import action
from shared.geometry import box_region
from shared.messages import BBox, CameraIntrinsics, Point3, Quaternion, Transform, decode, encode
from shared.ros.cdr import (
    GoalStatusRecord,
    TfRecord,
    crop_image,
    goal_status_array,
    read_goal_statuses,
    read_tf,
)
from shared.ros.codec import (
    CAMERA_INFO,
    CANCEL_GOAL_REQUEST,
    CANCEL_GOAL_RESPONSE,
    COMPRESSED_IMAGE,
    GOAL_STATUS_ARRAY,
    IMAGE,
    NTP,
    NTP_FEEDBACK_MESSAGE,
    NTP_GET_RESULT_REQUEST,
    NTP_GET_RESULT_RESPONSE,
    NTP_SEND_GOAL_REQUEST,
    NTP_SEND_GOAL_RESPONSE,
    OCCUPANCY_GRID,
    TF_MESSAGE,
    RosCodec,
)
from shared.ros.codes import GoalStatus
from shared.ros.convert import (
    intrinsics_from_camera_info,
    seconds_to_stamp,
    stamp_to_seconds,
    tf_message,
    transforms_from_tf,
)
from shared.ros.images import compressed_image, depth_image, encoded_size, image_to_array, rgb_image
from shared.settings import RosDistro

FUZZ = settings.get_profile("langnav-fuzz")

CODECS = {distro: RosCodec(distro) for distro in RosDistro}
READ_TYPES = [
    IMAGE,
    COMPRESSED_IMAGE,
    CAMERA_INFO,
    TF_MESSAGE,
    OCCUPANCY_GRID,
    GOAL_STATUS_ARRAY,
    NTP_SEND_GOAL_REQUEST,
    NTP_SEND_GOAL_RESPONSE,
    NTP_GET_RESULT_REQUEST,
    NTP_GET_RESULT_RESPONSE,
    NTP_FEEDBACK_MESSAGE,
    CANCEL_GOAL_REQUEST,
    CANCEL_GOAL_RESPONSE,
]
"""Every type a langnav service or the simulated robot decodes."""

_INT_RANGES = {
    "bool": (0, 1),
    "int8": (-(2**7), 2**7 - 1),
    "uint8": (0, 2**8 - 1),
    "byte": (0, 2**8 - 1),
    "char": (0, 2**8 - 1),
    "int16": (-(2**15), 2**15 - 1),
    "uint16": (0, 2**16 - 1),
    "int32": (-(2**31), 2**31 - 1),
    "uint32": (0, 2**32 - 1),
    "int64": (-(2**63), 2**63 - 1),
    "uint64": (0, 2**64 - 1),
}
# A NUL ends a CDR string on the wire, so it cannot round-trip inside one.
_strings = st.text(st.characters(exclude_characters="\x00", exclude_categories=["Cs"]), max_size=9)


def _base(name: str) -> st.SearchStrategy[Any]:
    if name == "string":
        return _strings
    if name == "bool":
        return st.booleans()
    if name == "float32":
        return st.floats(width=32)
    if name == "float64":
        return st.floats()
    low, high = _INT_RANGES[name]
    return st.integers(low, high)


def _deferred(store: Any, typename: str) -> st.SearchStrategy[dict[str, Any]]:
    # Deferred: message types nest, and the values of each are built only when drawn.
    return st.deferred(lambda: plain_values(store, typename))


def plain_values(store: Any, typename: str) -> st.SearchStrategy[dict[str, Any]]:
    """Return a strategy of plain values (:meth:`RosCodec.build` input) for ``typename``."""
    fields: dict[str, st.SearchStrategy[Any]] = {}
    for name, (kind, detail) in store.fielddefs[typename][1]:
        if kind == 1:
            fields[name] = _base(detail[0])
        elif kind == 2:
            fields[name] = _deferred(store, detail)
        else:
            (inner_kind, inner), size = detail
            if inner_kind == 2:
                item = _deferred(store, inner)
            else:
                item = _base(inner[0])
            if kind == 3:
                fields[name] = st.lists(item, min_size=size, max_size=size)
            elif inner_kind == 1 and inner[0] in ("uint8", "byte", "char"):
                fields[name] = st.binary(max_size=40).map(lambda b: np.frombuffer(b, np.uint8))
            else:
                fields[name] = st.lists(item, max_size=3)
    return st.fixed_dictionaries(fields)


@st.composite
def valid_cdr(draw: st.DrawFn, typename: str, distro: RosDistro = RosDistro.JAZZY) -> bytes:
    """Draw a payload of ``typename`` as a ROS 2 host in either byte order writes it."""
    codec = CODECS[distro]
    message = codec.build(typename, draw(plain_values(codec.store, typename)))
    little = draw(st.booleans())
    return bytes(codec.store.serialize_cdr(message, typename, little_endian=little))


@st.composite
def mangled(draw: st.DrawFn, cdr: bytes) -> bytes:
    """Return ``cdr`` damaged as a lossy link, a buggy robot or an attacker would."""
    data = bytearray(cdr)
    for _ in range(draw(st.integers(1, 3))):
        how = draw(st.sampled_from(["cut", "flip", "append", "length", "header", "splice"]))
        at = draw(st.integers(0, max(len(data) - 1, 0)))
        if how == "cut":
            del data[at:]
        elif how == "flip" and data:
            data[at] ^= 1 << draw(st.integers(0, 7))
        elif how == "append":
            data += draw(st.binary(min_size=1, max_size=16))
        elif how == "length" and len(data) >= 8:
            # A length or count field claiming far more than the payload holds.
            at = 4 + ((at - 4) // 4) * 4 if at >= 4 else 4
            big = draw(st.sampled_from([0xFFFFFFFF, 0x7FFFFFFF, 0x01000000, 0x00010000, 255]))
            data[at : at + 4] = struct.pack(draw(st.sampled_from(["<I", ">I"])), big)
        elif how == "header":
            # Another representation (a byte order the body was not written in, PL_CDR, XCDR2)
            # and any options.
            data[:2] = draw(st.sampled_from([b"\x00\x00", b"\x00\x01", b"\x00\x02", b"\x01\x00"]))
            data[2:4] = draw(st.binary(min_size=2, max_size=2))
        elif how == "splice":
            data[at:at] = draw(st.binary(min_size=1, max_size=8))
    return bytes(data)


def payloads(typename: str) -> st.SearchStrategy[bytes]:
    """Valid payloads of ``typename``, damaged ones, other types' and plain noise."""
    valid = valid_cdr(typename)
    return st.one_of(
        valid,
        valid.flatmap(mangled),
        st.sampled_from(READ_TYPES).flatmap(valid_cdr),
        st.binary(max_size=64),
        st.binary(max_size=12).map(lambda b: b"\x00\x01\x00\x00" + b),
    )


def within_memory(call: Callable[[], Any], data: bytes) -> Any:
    """Run ``call``; fail if it allocated much more than ``data``'s size at any moment."""
    tracemalloc.start()
    try:
        return call()
    finally:
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        limit = 2**20 + 64 * len(data)
        assert peak <= limit, f"{peak} bytes allocated for a {len(data)}-byte payload"


def outcome(call: Callable[[], Any]) -> tuple[bool, Any]:
    """Return (True, value) or (False, the ValueError's message); other exceptions propagate.

    The split shows in ``pytest --hypothesis-show-statistics``.
    """
    try:
        value = call()
    except ValueError as exc:
        assert str(exc), "a refusal says why"
        event("refused")
        return False, str(exc)
    event("read")
    return True, value


# ---------------------------------------------------------------- rosbags, every type


@pytest.mark.parametrize(
    ("typename", "distro"),
    [(t, RosDistro.JAZZY) for t in READ_TYPES]
    # Humble's NavigateToPose differs (an empty result); the other types are the same.
    + [(t, RosDistro.HUMBLE) for t in READ_TYPES if t.startswith(NTP)],
)
@FUZZ
@given(data=st.data())
def test_valid_payloads_round_trip_byte_for_byte(
    typename: str, distro: RosDistro, data: st.DataObject
) -> None:
    codec = CODECS[distro]
    cdr = data.draw(valid_cdr(typename, distro))
    message = codec.decode(cdr, typename)
    little = bool(cdr[1])
    assert bytes(codec.store.serialize_cdr(message, typename, little_endian=little)) == cdr


@pytest.mark.parametrize("typename", READ_TYPES)
@FUZZ
@given(data=st.data())
def test_any_payload_decodes_or_is_a_value_error(typename: str, data: st.DataObject) -> None:
    cdr = data.draw(payloads(typename))
    for codec in CODECS.values():
        outcome(partial(within_memory, partial(codec.decode, cdr, typename), cdr))


# ---------------------------------------------------------------- writers and readers agree

_sizes = st.tuples(st.integers(1, 7), st.integers(1, 7))


@FUZZ
@given(size=_sizes, seed=st.integers(0, 2**16), stamp=st.floats(0, 2**31 - 1), frame=_strings)
def test_a_written_colour_image_reads_back(
    size: tuple[int, int], seed: int, stamp: float, frame: str
) -> None:
    codec = CODECS[RosDistro.JAZZY]
    height, width = size
    pixels = np.random.default_rng(seed).integers(0, 256, (height, width, 3), dtype=np.uint8)
    cdr = codec.encode(rgb_image(codec, pixels, seconds_to_stamp(stamp), frame))
    message = codec.decode(cdr, IMAGE)
    assert np.array_equal(image_to_array(message), pixels)
    assert message.header.frame_id == frame
    assert stamp_to_seconds(message.header.stamp) == pytest.approx(stamp, abs=1e-6)


@FUZZ
@given(
    depth=st.tuples(_sizes, st.integers(0, 2**16)).map(
        lambda a: np.random.default_rng(a[1]).uniform(0.0, 60.0, a[0]).astype(np.float32)
    ),
    encoding=st.sampled_from(sorted(DEPTH_ENCODINGS)),
)
def test_a_written_depth_image_reads_back(depth: np.ndarray, encoding: str) -> None:
    codec = CODECS[RosDistro.JAZZY]
    cdr = codec.encode(depth_image(codec, depth, {"sec": 1, "nanosec": 2}, "cam", encoding))
    back = image_to_array(codec.decode(cdr, IMAGE))
    if encoding == "32FC1":
        assert np.array_equal(back, depth)
    else:  # whole millimetres, read back as float32 (its step near 65 m is 7.6e-6 m)
        assert np.abs(back - depth).max() <= 0.0005 + 1e-5


@FUZZ
@given(
    items=st.lists(
        st.tuples(
            st.integers(0, 2**31 - 1),
            st.integers(0, 10**9 - 1),
            _strings.filter(lambda f: not f.startswith("/")),
            _strings.filter(lambda f: not f.startswith("/")),
            st.tuples(*[st.floats(allow_nan=False, allow_infinity=False)] * 3),
            st.tuples(*[st.floats(-1, 1)] * 4),
        ),
        max_size=4,
    )
)
def test_a_written_tf_message_reads_back(
    items: list[tuple[int, int, str, str, tuple[float, ...], tuple[float, ...]]],
) -> None:
    codec = CODECS[RosDistro.JAZZY]
    pairs = [
        (
            {"sec": sec, "nanosec": ns},
            Transform(
                parent_frame=parent,
                child_frame=child,
                translation=Point3(x=t[0], y=t[1], z=t[2]),
                rotation=Quaternion(x=q[0], y=q[1], z=q[2], w=q[3]),
            ),
        )
        for sec, ns, parent, child, t, q in items
    ]
    cdr = codec.encode(tf_message(codec, pairs))
    assert read_tf(cdr) == [
        (sec + ns * 1e-9, parent, child, t, q) for sec, ns, parent, child, t, q in items
    ]
    assert [t for _, t in transforms_from_tf(codec.decode(cdr, TF_MESSAGE))] == [
        t for _, t in pairs
    ]


# ---------------------------------------------------------------- hand-written readers


def _same(a: Any, b: Any) -> bool:
    """Equal, NaN included (the readers copy floats bit for bit)."""
    return repr(a) == repr(b)


def _rosbags_tf(cdr: bytes) -> list[TfRecord]:
    message = CODECS[RosDistro.JAZZY].decode(cdr, TF_MESSAGE)
    out: list[TfRecord] = []
    for t in message.transforms:
        tr, q = t.transform.translation, t.transform.rotation
        out.append(
            (
                stamp_to_seconds(t.header.stamp),
                str(t.header.frame_id).lstrip("/"),
                str(t.child_frame_id).lstrip("/"),
                (tr.x, tr.y, tr.z),
                (q.x, q.y, q.z, q.w),
            )
        )
    return out


def _without_nul(cdr: bytes, text: bytes) -> bytes:
    """Return ``cdr`` with the NUL that ends the CDR string ``text`` made a letter."""
    assert text + b"\x00" in cdr
    return cdr.replace(text + b"\x00", text + b"X", 1)


_JAZZY = CODECS[RosDistro.JAZZY]
_TF_MAP = _JAZZY.encode(
    tf_message(
        _JAZZY,
        [
            (
                {"sec": 1, "nanosec": 0},
                Transform(
                    parent_frame="map",
                    child_frame="odom",
                    translation=Point3(x=1.0, y=0.0),
                    rotation=Quaternion(),
                ),
            )
        ],
    )
)
_TF_EMPTY_STRING = (
    b"\x00\x01\x00\x00" + struct.pack("<IiII", 1, 1, 2, 0) + b"\x02\0\0\0a\0" + bytes(62)
)
"""A TFMessage whose parent frame has length 0: CDR's empty string is 1 (its NUL)."""


@FUZZ
@given(cdr=payloads(TF_MESSAGE))
@example(cdr=_without_nul(_TF_MAP, b"map")).via("a name without its NUL lost its last letter")
@example(cdr=_TF_EMPTY_STRING).via("a string of length 0")
def test_read_tf_reads_what_rosbags_reads(cdr: bytes) -> None:
    ours = outcome(lambda: within_memory(lambda: read_tf(cdr), cdr))
    theirs = outcome(lambda: _rosbags_tf(cdr))
    assert ours[0] == theirs[0], (ours, theirs)
    if ours[0]:
        assert _same(ours[1], theirs[1])
    else:
        assert "TFMessage" in ours[1]


def _rosbags_statuses(cdr: bytes) -> list[GoalStatusRecord]:
    message = CODECS[RosDistro.JAZZY].decode(cdr, GOAL_STATUS_ARRAY)
    return [
        (
            bytes(s.goal_info.goal_id.uuid),
            int(s.goal_info.stamp.sec),
            int(s.goal_info.stamp.nanosec),
            int(s.status),
        )
        for s in message.status_list
    ]


@FUZZ
@given(cdr=payloads(GOAL_STATUS_ARRAY))
def test_read_goal_statuses_reads_what_rosbags_reads(cdr: bytes) -> None:
    ours = outcome(lambda: within_memory(lambda: read_goal_statuses(cdr), cdr))
    theirs = outcome(lambda: _rosbags_statuses(cdr))
    assert ours[0] == theirs[0], (ours, theirs)
    if ours[0]:
        assert ours[1] == theirs[1]
        assert read_goal_statuses(goal_status_array(ours[1])) == ours[1]
    else:
        assert "GoalStatusArray" in ours[1]


_ENCODINGS = ["rgb8", "bgr8", "rgba8", "bgra8", "mono8", "16UC1", "32FC1", "yuv422", ""]


@st.composite
def images(draw: st.DrawFn, encodings: list[str] = _ENCODINGS) -> bytes:
    """An Image whose size fields, encoding and data length mostly agree (and sometimes not)."""
    width, height = draw(st.integers(0, 6)), draw(st.integers(0, 6))
    encoding = draw(st.sampled_from(encodings))
    pixel = {"rgb8": 3, "bgr8": 3, "rgba8": 4, "bgra8": 4, "16UC1": 2, "32FC1": 4}.get(encoding, 1)
    step = max(width * pixel + draw(st.sampled_from([0, 0, 0, 0, 1, 3, -1])), 0)
    size = max(step * height + draw(st.sampled_from([0, 0, 0, 0, 2, -1, -5])), 0)
    codec = CODECS[RosDistro.JAZZY]
    message = codec.build(
        IMAGE,
        {
            "header": {"stamp": {"sec": 5, "nanosec": 6}, "frame_id": draw(_strings)},
            "height": height,
            "width": width,
            "encoding": encoding,
            "is_bigendian": draw(st.sampled_from([0, 1, 2])),
            "step": step,
            "data": np.frombuffer(draw(st.binary(min_size=size, max_size=size)), np.uint8),
        },
    )
    little = draw(st.booleans())
    return bytes(codec.store.serialize_cdr(message, IMAGE, little_endian=little))


_image_payloads = st.one_of(images(), images().flatmap(mangled), payloads(IMAGE))


@pytest.mark.parametrize("extra", [1, 3, 4, 9])
def test_a_crop_refuses_bytes_after_the_image_as_rosbags_does(extra: int) -> None:
    depth = np.ones((2, 3), np.float32)
    cdr = _JAZZY.encode(depth_image(_JAZZY, depth, {"sec": 1, "nanosec": 0}, "cam", "16UC1"))
    cdr += b"\x07" * extra
    if extra <= 3:  # the final alignment may follow
        _JAZZY.decode(cdr, IMAGE)
        crop_image(cdr, (0, 0, 1, 1))
        return
    with pytest.raises(ValueError, match="size mismatch"):
        _JAZZY.decode(cdr, IMAGE)
    with pytest.raises(ValueError, match="bytes after the message"):
        crop_image(cdr, (0, 0, 1, 1))


@pytest.mark.parametrize("text", [b"cam", b"16UC1"])
def test_a_crop_refuses_a_string_without_its_nul(text: bytes) -> None:
    depth = np.ones((2, 3), np.float32)
    cdr = _JAZZY.encode(depth_image(_JAZZY, depth, {"sec": 1, "nanosec": 0}, "cam", "16UC1"))
    with pytest.raises(ValueError, match="terminating NUL"):
        crop_image(_without_nul(cdr, text), (0, 0, 1, 1))
    with pytest.raises(ValueError, match="terminator"):
        _JAZZY.decode(_without_nul(cdr, text), IMAGE)


@FUZZ
@given(cdr=st.one_of(images(), _image_payloads), data=st.data())
def test_a_crop_is_the_region_of_the_image_rosbags_reads(cdr: bytes, data: st.DataObject) -> None:
    # Regions mostly inside the size the image claims, so that most crops could succeed.
    read, claimed = outcome(lambda: CODECS[RosDistro.JAZZY].decode(cdr, IMAGE))
    width, height = (claimed.width, claimed.height) if read else (4, 4)
    col0, row0 = data.draw(st.integers(-1, width)), data.draw(st.integers(-1, height))
    col1 = data.draw(st.integers(col0 + 1, width + 1) | st.integers(-1, width + 1))
    row1 = data.draw(st.integers(row0 + 1, height + 1) | st.integers(-1, height + 1))
    region = (col0, row0, col1, row1)
    ok, crop = outcome(lambda: within_memory(lambda: crop_image(cdr, region), cdr))
    if not ok:
        return
    codec = CODECS[RosDistro.JAZZY]
    original = codec.decode(cdr, IMAGE)
    cropped = codec.decode(crop, IMAGE)
    col0, row0, col1, row1 = region
    assert (cropped.width, cropped.height) == (col1 - col0, row1 - row0)
    assert (cropped.encoding, cropped.is_bigendian) == (original.encoding, original.is_bigendian)
    assert _same(cropped.header, original.header)
    pixel = cropped.step // cropped.width
    rows = np.asarray(original.data)[: original.step * original.height]
    rows = rows.reshape(original.height, original.step)
    expected = rows[row0:row1, col0 * pixel : col1 * pixel].reshape(-1)
    assert np.array_equal(np.asarray(cropped.data), expected)


@FUZZ
@given(cdr=_image_payloads)
def test_image_pixels_are_an_array_of_the_declared_size_or_a_value_error(cdr: bytes) -> None:
    ok, message = outcome(lambda: CODECS[RosDistro.JAZZY].decode(cdr, IMAGE))
    if not ok:
        return
    ok, pixels = outcome(lambda: within_memory(lambda: image_to_array(message), cdr))
    if not ok:
        return
    if message.encoding in DEPTH_ENCODINGS:
        assert pixels.shape == (message.height, message.width)
        assert pixels.dtype == np.float32
    else:
        assert pixels.shape == (message.height, message.width, 3)
        assert pixels.dtype == np.uint8


@FUZZ
@given(cdr=_image_payloads, stream=st.sampled_from([COLOR_ENCODINGS, DEPTH_ENCODINGS]))
def test_the_coordinator_reads_an_image_header_or_refuses_it(
    cdr: bytes, stream: frozenset[str]
) -> None:
    ok, image = outcome(
        lambda: within_memory(lambda: read_image(CODECS[RosDistro.JAZZY], cdr, 1.0, stream), cdr)
    )
    if ok:
        assert image.header.encoding in stream
        assert image.header.width > 0 and image.header.height > 0 and image.header.frame_id


_edges = st.floats(-1e6, 1e6) | st.sampled_from([-1e308, 1e308, 0.5, 2.0])


@FUZZ
@given(
    cdr=st.one_of(images(sorted(DEPTH_ENCODINGS)), _image_payloads),
    edges=st.tuples(_edges, _edges, _edges, _edges),
    margin=st.integers(0, 9),
)
def test_the_depth_sent_for_a_box_is_its_region_or_a_value_error(
    cdr: bytes, edges: tuple[float, float, float, float], margin: int
) -> None:
    (x0, x1), (y0, y1) = sorted(edges[::2]), sorted(edges[1::2])
    if not (x0 < x1 and y0 < y1):
        return
    ok, depth = outcome(lambda: read_image(CODECS[RosDistro.JAZZY], cdr, 1.0, DEPTH_ENCODINGS))
    if not ok:
        return
    bbox = BBox(x_min=x0, y_min=y0, x_max=x1, y_max=y1)
    ok, sent = outcome(lambda: within_memory(lambda: depth_for_box(depth, bbox, margin), cdr))
    if not ok:
        return
    payload, offset = sent
    image = CODECS[RosDistro.JAZZY].decode(payload, IMAGE)
    if offset is None:
        assert payload == cdr
    else:
        col0, row0, col1, row1 = box_region(bbox, depth.header.width, depth.header.height, margin)
        assert offset == (col0, row0)
        assert (image.width, image.height) == (col1 - col0, row1 - row0)


# ---------------------------------------------------------------- compressed images


def _encoded(fmt: str, width: int, height: int, seed: int, **options: Any) -> bytes:
    pixels = np.random.default_rng(seed).integers(0, 255, (height, width, 3), dtype=np.uint8)
    buffer = io.BytesIO()
    PilImage.fromarray(pixels).save(buffer, format=fmt, **options)
    return buffer.getvalue()


@st.composite
def encoded_images(draw: st.DrawFn) -> tuple[bytes, tuple[str, int, int]]:
    """A JPEG (baseline or progressive, with or without EXIF) or PNG and its kind and size."""
    width, height = draw(st.integers(1, 40)), draw(st.integers(1, 40))
    seed = draw(st.integers(0, 9))
    if draw(st.booleans()):
        return _encoded("PNG", width, height, seed), ("png", width, height)
    options: dict[str, Any] = {"progressive": draw(st.booleans())}
    if draw(st.booleans()):
        options["exif"] = b"Exif\x00\x00" + draw(st.binary(max_size=40))
    return _encoded("JPEG", width, height, seed, **options), ("jpeg", width, height)


@FUZZ
@given(image=encoded_images())
def test_an_encoded_image_tells_its_size(image: tuple[bytes, tuple[str, int, int]]) -> None:
    data, expected = image
    assert encoded_size(data) == expected


@FUZZ
@given(
    data=st.one_of(
        encoded_images().map(lambda image: image[0]).flatmap(mangled),
        st.binary(max_size=40).map(lambda b: b"\xff\xd8" + b),
        st.binary(max_size=40).map(lambda b: b"\x89PNG\r\n\x1a\n" + b),
        st.binary(max_size=40),
    )
)
@example(data=b"\xff\xd8" + b"\xff\x01" * 3 + b"\xff\xc0\x00\x11\x08\x00\x07\x00\x05")
def test_any_bytes_have_an_encoded_size_or_a_value_error(data: bytes) -> None:
    ok, value = outcome(lambda: within_memory(lambda: encoded_size(data), data))
    if ok:
        kind, width, height = value
        assert kind in ("jpeg", "png") and width > 0 and height > 0


@st.composite
def compressed_payloads(draw: st.DrawFn) -> bytes:
    """A CompressedImage holding an encoded image, noise, or a depth format."""
    codec = CODECS[RosDistro.JAZZY]
    image = draw(st.one_of(encoded_images().map(lambda i: i[0]), st.binary(max_size=30)))
    fmt = draw(st.sampled_from(["rgb8; jpeg compressed bgr8", "png", "16UC1; compressedDepth"]))
    message = compressed_image(codec, image, fmt, {"sec": 1, "nanosec": 2}, draw(_strings))
    return bytes(
        codec.store.serialize_cdr(message, COMPRESSED_IMAGE, little_endian=draw(st.booleans()))
    )


@FUZZ
@given(cdr=st.one_of(compressed_payloads(), compressed_payloads().flatmap(mangled)))
def test_the_coordinator_reads_a_compressed_header_or_refuses_it(cdr: bytes) -> None:
    codec = CODECS[RosDistro.JAZZY]
    ok, image = outcome(lambda: within_memory(lambda: read_compressed(codec, cdr, 1.0), cdr))
    if not ok:
        return
    message = codec.decode(cdr, COMPRESSED_IMAGE)
    assert (image.header.encoding, image.header.width, image.header.height) == encoded_size(
        message.data
    )
    back = codec.decode(codec.encode(message), COMPRESSED_IMAGE)
    assert bytes(back.data) == bytes(message.data) and back.format == message.format


# ---------------------------------------------------------------- TF, camera info, map intake


_FRAMES = ["map", "odom", "/base_link", "camera", ""]
_coordinates = st.floats(allow_nan=False, allow_infinity=False) | st.sampled_from([1e308, -1e308])


@st.composite
def tf_trees(draw: st.DrawFn) -> bytes:
    """A TFMessage linking a few frames (loops, re-parenting and huge offsets included)."""
    transforms = []
    for _ in range(draw(st.integers(1, 6))):
        parent, child = draw(st.sampled_from(_FRAMES)), draw(st.sampled_from(_FRAMES))
        translation = draw(st.tuples(_coordinates, _coordinates, _coordinates))
        rotation = draw(st.tuples(*[st.floats(-2, 2) | st.floats()] * 4))
        stamp = {"sec": draw(st.integers(0, 3)), "nanosec": draw(st.integers(0, 10**9 - 1))}
        transforms.append(
            {
                "header": {"stamp": stamp, "frame_id": parent},
                "child_frame_id": child,
                "transform": {
                    "translation": dict(zip("xyz", translation, strict=True)),
                    "rotation": dict(zip("xyzw", rotation, strict=True)),
                },
            }
        )
    codec = CODECS[RosDistro.JAZZY]
    message = codec.build(TF_MESSAGE, {"transforms": transforms})
    little = draw(st.booleans())
    return bytes(codec.store.serialize_cdr(message, TF_MESSAGE, little_endian=little))


def _tf_cdr(*edges: tuple[str, str, float]) -> bytes:
    codec = CODECS[RosDistro.JAZZY]
    transforms = [
        {
            "header": {"stamp": {"sec": 1, "nanosec": 0}, "frame_id": parent},
            "child_frame_id": child,
            "transform": {"translation": {"x": x}, "rotation": {"w": 1.0}},
        }
        for parent, child, x in edges
    ]
    return codec.encode(codec.build(TF_MESSAGE, {"transforms": transforms}))


@FUZZ
@given(
    samples=st.lists(st.one_of(tf_trees(), payloads(TF_MESSAGE)), min_size=1, max_size=3),
    static=st.booleans(),
    at=st.none() | st.floats(-1, 5) | st.floats(),
)
@example(
    samples=[_tf_cdr(("map", "odom", 1e308), ("odom", "base_link", 1e308))], static=False, at=1.0
).via("two finite offsets whose sum overflowed to a translation of inf and nan")
def test_the_coordinators_tf_intake_gives_a_finite_transform_or_a_tf_error(
    samples: list[bytes], static: bool, at: float | None
) -> None:
    # As the coordinator's robot adapter: read_tf, then add_parts each (ValueError refuses).
    buffer = TfBuffer()
    frames = set()
    for cdr in samples:
        ok, items = outcome(partial(read_tf, cdr))
        for stamp, parent, child, translation, rotation in items if ok else []:
            try:
                buffer.add_parts(stamp, parent, child, translation, rotation, static=static)
            except ValueError as exc:
                assert str(exc)
                continue
            frames |= {parent, child}
    for target in sorted(frames):
        for source in sorted(frames):
            try:
                transform = buffer.lookup_message(target, source, at)
            except TfError as exc:
                assert str(exc)
                continue
            # What the coordinator sends on (GoalQuery.camera_to_map, RobotStatus.pose) must
            # be numbers JSON carries.
            values = transform.translation.model_dump().values()
            assert all(math.isfinite(v) for v in values), transform
            q = transform.rotation
            assert math.sqrt(q.x**2 + q.y**2 + q.z**2 + q.w**2) == pytest.approx(1.0)


def _camera_info(k: list[float]) -> bytes:
    codec = CODECS[RosDistro.JAZZY]
    return codec.encode(codec.build(CAMERA_INFO, {"width": 640, "height": 480, "k": k}))


@FUZZ
@given(cdr=payloads(CAMERA_INFO))
@example(cdr=_camera_info([500.0, 0, math.nan, 0, 500.0, 240.0, 0, 0, 1])).via("cx of NaN")
@example(cdr=_camera_info([math.inf, 0, 320.0, 0, 500.0, 240.0, 0, 0, 1])).via("fx of inf")
def test_camera_info_gives_intrinsics_or_a_value_error(cdr: bytes) -> None:
    codec = CODECS[RosDistro.JAZZY]
    ok, intrinsics = outcome(lambda: intrinsics_from_camera_info(codec.decode(cdr, CAMERA_INFO)))
    if ok:
        assert intrinsics.width > 0 and intrinsics.height > 0 and intrinsics.fx > 0
        # The intrinsics travel on in every GoalQuery: JSON must carry them.
        assert decode(CameraIntrinsics, encode(intrinsics)) == intrinsics


@st.composite
def grids(draw: st.DrawFn) -> bytes:
    """An OccupancyGrid whose cell count may or may not match its size."""
    codec = CODECS[RosDistro.JAZZY]
    values = draw(plain_values(codec.store, OCCUPANCY_GRID))
    width, height = draw(st.integers(0, 5)), draw(st.integers(0, 5))
    cells = width * height + draw(st.sampled_from([0, 0, 0, 1, -1]))
    values["info"] = {**values["info"], "width": width, "height": height}
    values["data"] = np.zeros(max(cells, 0), np.int8)
    message = codec.build(OCCUPANCY_GRID, values)
    little = draw(st.booleans())
    return bytes(codec.store.serialize_cdr(message, OCCUPANCY_GRID, little_endian=little))


@FUZZ
@given(cdr=st.one_of(grids(), grids().flatmap(mangled), payloads(OCCUPANCY_GRID)))
def test_a_map_is_a_grid_or_a_value_error(cdr: bytes) -> None:
    codec = CODECS[RosDistro.JAZZY]
    ok, grid = outcome(lambda: read_grid(codec.decode(cdr, OCCUPANCY_GRID)))
    if ok:
        assert grid.cells.shape == (grid.cells.shape[0], grid.cells.shape[1])
        assert grid.cells.size > 0


# ---------------------------------------------------------------- the navigator's readings


def _finite_floats(value: Any) -> bool:
    if isinstance(value, float):
        return math.isfinite(value)
    if isinstance(value, dict):
        return all(_finite_floats(v) for v in value.values())
    return True


@pytest.mark.parametrize("distro", list(RosDistro))
@FUZZ
@given(data=st.data())
def test_nav2_answers_become_messages_that_survive_the_wire(
    distro: RosDistro, data: st.DataObject
) -> None:
    codec = CODECS[distro]
    kind = data.draw(
        st.sampled_from([NTP_FEEDBACK_MESSAGE, NTP_GET_RESULT_RESPONSE, CANCEL_GOAL_RESPONSE])
    )
    ok, response = outcome(lambda: codec.decode(data.draw(payloads(kind)), kind))
    if not ok:
        return
    if kind == NTP_FEEDBACK_MESSAGE:
        message: BaseModel = progress_from_feedback("r1", response)
    elif kind == NTP_GET_RESULT_RESPONSE:
        message = result_from_response("r1", response)
    else:
        known = data.draw(st.none() | st.sampled_from(list(GoalStatus)))
        message = cancel_reply_from_response("r1", bytes(16), response, known=known)
    # Nav2's floats may be NaN (a float32 on the wire): shared.messages writes those as null,
    # which no reader takes back -- reported, not this reader's to decide.
    if _finite_floats(message.model_dump()):
        assert decode(type(message), encode(message)) == message


@FUZZ
@given(
    text=st.text(max_size=50)
    | st.uuids().map(str)
    | st.uuids().map(lambda u: "{" + u.hex.upper() + "}")
    | st.uuids().map(lambda u: u.urn),
    goal_id=st.binary(min_size=16, max_size=16),
)
def test_a_goal_id_text_is_sixteen_bytes_or_a_value_error(text: str, goal_id: bytes) -> None:
    assert action.goal_id_bytes(action.goal_id_text(goal_id)) == goal_id
    ok, value = outcome(lambda: action.goal_id_bytes(text))
    if ok:
        assert len(value) == 16
