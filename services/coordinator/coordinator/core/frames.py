"""The latest synchronized RGB-D pair of a robot, its intrinsics, and capturing a request's view.

Images are kept as the CDR bytes they arrived in (the vlm service gets exactly those bytes,
grounding the box's region of the depth image), with their decoded header beside them. A
colour and a depth image form a pair when their stamps agree within a tolerance; the newest
pair wins.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

from coordinator.core.tf import TfBuffer, TfError
from shared.geometry import box_region
from shared.messages import BBox, CameraIntrinsics, ErrorCode, ErrorInfo, Point3, Transform
from shared.ros.cdr import crop_image
from shared.ros.codec import COMPRESSED_IMAGE, IMAGE, RosCodec
from shared.ros.convert import stamp_to_seconds
from shared.ros.images import check_colour_format, encoded_size

COLOR_ENCODINGS = frozenset({"rgb8", "bgr8", "rgba8", "bgra8", "mono8"})
DEPTH_ENCODINGS = frozenset({"16UC1", "32FC1"})


class CaptureError(Exception):
    """The request's view cannot be captured; ``error`` says why."""

    def __init__(self, error: ErrorInfo) -> None:
        super().__init__(error.message)
        self.error = error


def _no_frame(message: str) -> CaptureError:
    return CaptureError(ErrorInfo(code=ErrorCode.NO_FRAME, message=message))


@dataclass(frozen=True)
class ImageHeader:
    """What the coordinator needs to know of an image without its pixels."""

    stamp: float
    frame_id: str
    width: int
    height: int
    encoding: str


@dataclass(frozen=True)
class RawImage:
    """An image as received: its CDR bytes, header, and local receive time (monotonic)."""

    cdr: bytes
    header: ImageHeader
    received: float


def read_image(codec: RosCodec, cdr: bytes, received: float, encodings: frozenset[str]) -> RawImage:
    """Decode an Image's header; raise ``ValueError`` if it is unreadable or of another kind."""
    message = codec.decode(cdr, IMAGE)
    header = ImageHeader(
        stamp=stamp_to_seconds(message.header.stamp),
        frame_id=str(message.header.frame_id).lstrip("/"),
        width=int(message.width),
        height=int(message.height),
        encoding=str(message.encoding),
    )
    if header.encoding not in encodings:
        raise ValueError(
            f"encoding {header.encoding!r} is not one of {', '.join(sorted(encodings))}"
        )
    if header.width <= 0 or header.height <= 0 or not header.frame_id:
        raise ValueError(f"image header {header} has no size or no frame_id")
    return RawImage(cdr=cdr, header=header, received=received)


def read_compressed(codec: RosCodec, cdr: bytes, received: float) -> RawImage:
    """Decode a colour CompressedImage's header (size and jpeg/png from the image's own).

    Raise ``ValueError`` if it is unreadable, no JPEG or PNG, or says it holds depth.
    """
    message = codec.decode(cdr, COMPRESSED_IMAGE)
    check_colour_format(str(message.format))
    kind, width, height = encoded_size(message.data)
    header = ImageHeader(
        stamp=stamp_to_seconds(message.header.stamp),
        frame_id=str(message.header.frame_id).lstrip("/"),
        width=width,
        height=height,
        encoding=kind,
    )
    if not header.frame_id:
        raise ValueError(f"image header {header} has no frame_id")
    return RawImage(cdr=cdr, header=header, received=received)


def depth_for_box(depth: RawImage, bbox: BBox, margin: int) -> tuple[bytes, tuple[int, int] | None]:
    """Return the depth Image CDR of the box's region widened by ``margin``, and its offset.

    Grounding reads only those pixels. A region that misses the image sends the whole image
    (offset None), for grounding to say what is wrong with the box. Raises ``ValueError`` if
    the image's data does not fit its header.
    """
    width, height = depth.header.width, depth.header.height
    region = box_region(bbox, width, height, margin)
    col0, row0, col1, row1 = region
    if col0 >= col1 or row0 >= row1:
        return depth.cdr, None
    return crop_image(depth.cdr, region), (col0, row0)


@dataclass(frozen=True)
class FramePair:
    """A colour image and the depth image taken at the same instant."""

    color: RawImage
    depth: RawImage

    @property
    def stamp(self) -> float:
        """The capture time (the colour image's stamp)."""
        return self.color.header.stamp

    @property
    def received(self) -> float:
        """When the pair became complete (monotonic)."""
        return max(self.color.received, self.depth.received)


class FrameStore:
    """The newest synchronized pair, camera intrinsics, and why images were last refused."""

    def __init__(
        self,
        *,
        sync_tolerance_s: float = 0.001,
        keep: int = 10,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.sync_tolerance_s = sync_tolerance_s
        self.clock = clock
        self._colors: deque[RawImage] = deque(maxlen=keep)
        self._depths: deque[RawImage] = deque(maxlen=keep)
        self._pair: FramePair | None = None
        self._intrinsics: CameraIntrinsics | None = None
        self._problems: dict[str, str] = {}
        self._cond = threading.Condition()

    def add_color(self, image: RawImage) -> FramePair | None:
        """Add a colour image; return the pair it completes, if it does."""
        return self._add(image, self._colors, self._depths, color_first=True)

    def add_depth(self, image: RawImage) -> FramePair | None:
        """Add a depth image; return the pair it completes, if it does."""
        return self._add(image, self._depths, self._colors, color_first=False)

    def _add(
        self,
        image: RawImage,
        mine: deque[RawImage],
        others: deque[RawImage],
        *,
        color_first: bool,
    ) -> FramePair | None:
        stamp = image.header.stamp
        with self._cond:
            self._problems.pop("color" if color_first else "depth", None)
            mine.append(image)
            match = min(others, key=lambda o: abs(o.header.stamp - stamp), default=None)
            if match is None or abs(match.header.stamp - stamp) > self.sync_tolerance_s:
                return None
            pair = FramePair(image, match) if color_first else FramePair(match, image)
            if self._pair is not None and pair.stamp < self._pair.stamp:
                return None  # a late straggler: keep the newer view
            self._pair = pair
            self._cond.notify_all()
            return pair

    def note_problem(self, stream: str, message: str) -> None:
        """Remember why the latest image of ``stream`` was refused (shown in ``no_frame``)."""
        with self._cond:
            self._problems[stream] = message

    def problems(self) -> dict[str, str]:
        """Return the streams whose latest image was refused, and why."""
        with self._cond:
            return dict(self._problems)

    def set_intrinsics(self, intrinsics: CameraIntrinsics) -> None:
        """Store the camera's intrinsics (from camera_info)."""
        with self._cond:
            self._problems.pop("camera_info", None)
            self._intrinsics = intrinsics

    @property
    def intrinsics(self) -> CameraIntrinsics | None:
        """The latest intrinsics, if camera_info has been received."""
        with self._cond:
            return self._intrinsics

    def latest(self) -> FramePair | None:
        """Return the newest pair, however old."""
        with self._cond:
            return self._pair

    def fresh(self, max_age_s: float) -> FramePair | None:
        """Return the newest pair if it was completed at most ``max_age_s`` ago."""
        with self._cond:
            return self._fresh(max_age_s)

    def wait_fresh(self, max_age_s: float, timeout_s: float) -> FramePair | None:
        """Return a fresh pair, waiting up to ``timeout_s`` for one to arrive."""
        with self._cond:
            self._cond.wait_for(lambda: self._fresh(max_age_s) is not None, timeout=timeout_s)
            return self._fresh(max_age_s)

    def wait_newer(self, after: float, timeout_s: float) -> FramePair | None:
        """Wait up to ``timeout_s`` for a pair completed after ``after`` (monotonic); the
        newest pair then, newer or not."""
        with self._cond:
            self._cond.wait_for(
                lambda: self._pair is not None and self._pair.received > after, timeout=timeout_s
            )
            return self._pair

    def _fresh(self, max_age_s: float) -> FramePair | None:
        pair = self._pair
        if pair is None or self.clock() - pair.received > max_age_s:
            return None
        return pair


@dataclass(frozen=True)
class Capture:
    """What a request works from: one RGB-D pair, its intrinsics, and where the camera was."""

    pair: FramePair
    intrinsics: CameraIntrinsics
    camera_to_map: Transform
    base_in_map: Point3 | None = None
    """Where the robot's base was at the image stamp, if TF links it to the map."""


def capture(
    frames: FrameStore,
    tf: TfBuffer,
    *,
    map_frame: str,
    max_age_s: float,
    wait_s: float,
    base_frame: str | None = None,
) -> Capture:
    """Take the newest fresh pair and look up ``map <- camera`` (and the base) at its stamp.

    Raises :class:`CaptureError` (``no_frame`` or ``tf_unavailable``) when that is not possible.
    """
    pair = frames.wait_fresh(max_age_s, wait_s)
    if pair is None:
        latest = frames.latest()
        if latest is None:
            why = "no synchronized RGB and depth images have been received"
        else:
            age = frames.clock() - latest.received
            why = f"the newest RGB-D pair is {age:.1f} s old (limit {max_age_s:g} s)"
        problems = "; ".join(f"{k}: {v}" for k, v in sorted(frames.problems().items()))
        message = f"No camera frame from the robot: {why}" + (f" ({problems})" if problems else "")
        raise _no_frame(message)
    intrinsics = frames.intrinsics
    color = pair.color.header
    if intrinsics is None:
        raise _no_frame("No camera_info received from the robot")
    if (intrinsics.width, intrinsics.height) != (color.width, color.height):
        raise _no_frame(
            f"camera_info is {intrinsics.width}x{intrinsics.height} but the image "
            f"is {color.width}x{color.height}"
        )
    if intrinsics.frame_id != color.frame_id:
        raise _no_frame(
            f"camera_info is for frame {intrinsics.frame_id!r} but the image is in "
            f"{color.frame_id!r}"
        )
    depth = pair.depth.header
    if (depth.width, depth.height) != (color.width, color.height):
        raise _no_frame(
            f"the depth image is {depth.width}x{depth.height} but the colour image "
            f"is {color.width}x{color.height}; depth must be aligned to colour"
        )
    try:
        camera_to_map = tf.lookup_message(map_frame, color.frame_id, color.stamp)
    except TfError as exc:
        raise CaptureError(
            ErrorInfo(
                code=ErrorCode.TF_UNAVAILABLE,
                message=f"Cannot place the camera in {map_frame!r} at the image time: {exc}",
            )
        ) from None
    base_in_map: Point3 | None = None
    if base_frame is not None:
        try:
            x, y, z = tf.lookup(map_frame, base_frame, color.stamp).translation
            base_in_map = Point3(x=x, y=y, z=z)
        except TfError:
            pass  # grounding then measures from the camera's floor point
    return Capture(
        pair=pair, intrinsics=intrinsics, camera_to_map=camera_to_map, base_in_map=base_in_map
    )
