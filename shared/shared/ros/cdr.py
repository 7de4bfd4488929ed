"""CDR read and written directly, for the hot paths where rosbags' messages cost too much.

The coordinator reads every robot's /tf at its full rate and crops every request's depth image;
an action server publishes its whole goal list on each change. Each reads and writes what
rosbags does (tests/shared and tests/fuzz hold them to it).
"""

from __future__ import annotations

import struct
from collections.abc import Iterable

import numpy as np

from shared.ros.codec import GOAL_STATUS_ARRAY, IMAGE, TF_MESSAGE
from shared.ros.images import pixel_size

TfRecord = tuple[float, str, str, tuple[float, float, float], tuple[float, float, float, float]]
"""One transform of a TFMessage: stamp (s), parent frame, child frame, translation, rotation."""


def read_tf(cdr: bytes | memoryview) -> list[TfRecord]:
    """Return a TFMessage's transforms, read from the CDR directly (``ValueError`` if unreadable).

    Frame names lose a leading "/", as in :func:`shared.ros.convert.transforms_from_tf`. The
    coordinator reads every robot's /tf at its full rate, where rosbags' decode and the message
    models cost 2/3 of the time a sample took.
    """
    body, endian = _cdr_body(memoryview(cdr).cast("B"), TF_MESSAGE)
    out: list[TfRecord] = []
    try:
        count: int = struct.unpack_from(endian + "I", body, 0)[0]
        if count > len(body) // _TF_MIN_BYTES:
            raise IndexError(f"{count} transforms announced in {len(body)} bytes")
        at = 4
        for _ in range(count):
            at = _align4(at)
            sec, nanosec = struct.unpack_from(endian + "iI", body, at)
            parent, at = _cdr_string(body, at + 8, endian)
            child, at = _cdr_string(body, _align4(at), endian)
            at = (at + 7) & ~7  # float64s align to 8
            tx, ty, tz, qx, qy, qz, qw = struct.unpack_from(endian + "7d", body, at)
            at += 56
            out.append(
                (
                    sec + nanosec * 1e-9,
                    parent.lstrip("/"),
                    child.lstrip("/"),
                    (tx, ty, tz),
                    (qx, qy, qz, qw),
                )
            )
    except (struct.error, IndexError, UnicodeDecodeError) as exc:
        raise ValueError(f"cannot decode tf2_msgs/msg/TFMessage: {exc}") from exc
    _check_end(body, at, TF_MESSAGE)
    return out


_TF_MIN_BYTES = 72
"""The least a TransformStamped takes: stamp, two string lengths, seven float64s."""


GoalStatusRecord = tuple[bytes, int, int, int]
"""One entry of a GoalStatusArray: goal id (16 bytes), stamp sec, stamp nanosec, status."""


def goal_status_array(statuses: Iterable[GoalStatusRecord]) -> bytes:
    """Return the little-endian CDR of an ``action_msgs/msg/GoalStatusArray``.

    An action server lists every goal of its last 15 minutes (rcl's result timeout) and
    publishes the whole list on each change; building it through rosbags cost a simulated
    robot ~0.1 ms per listed goal.
    """
    entries = list(statuses)
    out = bytearray(b"\x00\x01\x00\x00")
    out += struct.pack("<I", len(entries))
    for goal_id, sec, nanosec, status in entries:
        if len(goal_id) != 16:
            raise ValueError(f"a goal id has 16 bytes, not {len(goal_id)}")
        out += goal_id
        out += bytes(_align4(len(out) - 4) - (len(out) - 4))  # offsets count from the body
        out += struct.pack("<iIb", sec, nanosec, status)
    return bytes(out)


def read_goal_statuses(cdr: bytes | memoryview) -> list[GoalStatusRecord]:
    """Return a GoalStatusArray's entries, read from the CDR (``ValueError`` if unreadable)."""
    body, endian = _cdr_body(memoryview(cdr).cast("B"), GOAL_STATUS_ARRAY)
    out: list[GoalStatusRecord] = []
    try:
        count: int = struct.unpack_from(endian + "I", body, 0)[0]
        if count > len(body) // _GOAL_STATUS_MIN_BYTES:
            raise IndexError(f"{count} statuses announced in {len(body)} bytes")
        at = 4
        for _ in range(count):
            goal_id = bytes(body[at : at + 16])
            at = _align4(at + 16)
            # A truncated id leaves ``at`` past the end: unpack_from raises.
            sec, nanosec, status = struct.unpack_from(endian + "iIb", body, at)
            at += 9
            out.append((goal_id, sec, nanosec, status))
    except (struct.error, IndexError) as exc:
        raise ValueError(f"cannot decode action_msgs/msg/GoalStatusArray: {exc}") from exc
    _check_end(body, at, GOAL_STATUS_ARRAY)
    return out


_GOAL_STATUS_MIN_BYTES = 25
"""The least a GoalStatus takes: a 16-byte id, a stamp, the status byte."""


def crop_image(cdr: bytes | memoryview, region: tuple[int, int, int, int]) -> bytes:
    """Return the pixels ``[col0, col1) x [row0, row1)`` of an Image (CDR in, CDR out).

    Same header, encoding and byte order; ``step`` becomes the crop's row size. The message is
    read and written directly (no message objects: the coordinator crops every request's depth
    image, and rosbags' decode and build took most of that time). Raises ``ValueError`` on bytes
    that are not an Image, an encoding we do not read, data shorter than its size, or a region
    that is empty or not inside the image.
    """
    view = memoryview(cdr).cast("B")
    body, endian = _cdr_body(view, IMAGE, min_size=4)
    try:
        frame_end = _cdr_string_end(body, 8, endian)  # after stamp (sec, nanosec)
        size_at = _align4(frame_end)
        height, width = struct.unpack_from(endian + "II", body, size_at)
        encoding_end = _cdr_string_end(body, size_at + 8, endian)
        encoding = bytes(body[size_at + 12 : encoding_end]).rstrip(b"\0").decode()
        is_bigendian = body[encoding_end]
        step_at = _align4(encoding_end + 1)
        step, size = struct.unpack_from(endian + "II", body, step_at)
    except (struct.error, IndexError, UnicodeDecodeError) as exc:
        raise ValueError(f"cannot decode sensor_msgs/msg/Image: {exc}") from exc
    data = body[step_at + 8 : step_at + 8 + size]
    if len(data) < size:
        raise ValueError(f"cannot decode sensor_msgs/msg/Image: {size} data bytes announced")
    _check_end(body, step_at + 8 + size, IMAGE)
    col0, row0, col1, row1 = region
    pixel = pixel_size(encoding)
    if not (0 <= col0 < col1 <= width and 0 <= row0 < row1 <= height):
        raise ValueError(f"region {region} is empty or not inside the {width}x{height} image")
    if step < width * pixel or size < step * height:
        raise ValueError(
            f"image data of {size} bytes does not fit {width}x{height} {encoding} step {step}"
        )
    rows = np.frombuffer(data, dtype=np.uint8, count=step * height).reshape(height, step)
    crop = rows[row0:row1, col0 * pixel : col1 * pixel]
    crop_step = (col1 - col0) * pixel
    # The options half of the encapsulation header is zeroed, as rosbags writes it: CycloneDDS
    # keeps its trailing padding count there, which the crop's new length would make wrong.
    head = bytearray(view[:2]) + b"\x00\x00" + body[:frame_end]
    head += bytes(_align4(len(head) - 4) - (len(head) - 4))
    head += struct.pack(endian + "II", row1 - row0, col1 - col0)
    head += body[size_at + 8 : encoding_end]  # the encoding string, as it was
    head.append(is_bigendian)
    head += bytes(_align4(len(head) - 4) - (len(head) - 4))
    head += struct.pack(endian + "II", crop_step, crop.size)
    return bytes(head) + np.ascontiguousarray(crop).tobytes()


def _cdr_body(view: memoryview, typename: str, min_size: int = 8) -> tuple[memoryview, str]:
    """Return the CDR body after its encapsulation header and its struct byte order."""
    if len(view) < min_size or bytes(view[:2]) not in (b"\x00\x00", b"\x00\x01"):
        raise ValueError(f"cannot decode {typename}: not CDR")
    # CDR aligns relative to the end of the encapsulation header.
    return view[4:], "<" if view[1] else ">"


def _check_end(body: memoryview, at: int, typename: str) -> None:
    if at + 3 < len(body):  # as rosbags: at most the final alignment may follow
        raise ValueError(f"cannot decode {typename}: bytes after the message")


def _align4(offset: int) -> int:
    return (offset + 3) & ~3


def _cdr_string_end(body: memoryview, at: int, endian: str) -> int:
    """Return the offset just past the CDR string at ``at`` (uint32 length, then the bytes).

    The length counts a final NUL, as rosbags requires: without it a name lost its last
    character unnoticed.
    """
    length: int = struct.unpack_from(endian + "I", body, at)[0]
    end = at + 4 + length
    if end > len(body):
        raise IndexError(f"a string of {length} bytes runs past the message")
    if length == 0 or body[end - 1] != 0:
        raise IndexError(f"the string at byte {at} has no terminating NUL")
    return end


def _cdr_string(body: memoryview, at: int, endian: str) -> tuple[str, int]:
    """Return the CDR string at ``at`` (its length counts the final NUL) and the offset after."""
    end = _cdr_string_end(body, at, endian)
    return bytes(body[at + 4 : end - 1]).decode(), end
