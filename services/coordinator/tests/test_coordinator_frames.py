"""Frame store: header decoding, RGB-D pairing by stamp, freshness, and capturing a view."""

from __future__ import annotations

import io
import threading

import numpy as np
import pytest
from PIL import Image

from coordinator.core.frames import (
    COLOR_ENCODINGS,
    DEPTH_ENCODINGS,
    CaptureError,
    FrameStore,
    RawImage,
    capture,
    depth_for_box,
    read_compressed,
    read_image,
)
from coordinator.core.tf import TfBuffer
from shared.messages import BBox, CameraIntrinsics, ErrorCode, Point3, Quaternion, Transform
from shared.ros.codec import IMAGE, RosCodec
from shared.ros.convert import seconds_to_stamp
from shared.ros.images import compressed_image, depth_image, rgb_image

CODEC = RosCodec()
OPTICAL = "camera_color_optical_frame"


class Clock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def color(stamp: float, received: float = 100.0, width: int = 4, height: int = 3) -> RawImage:
    pixels = np.zeros((height, width, 3), dtype=np.uint8)
    cdr = CODEC.encode(rgb_image(CODEC, pixels, seconds_to_stamp(stamp), OPTICAL))
    return read_image(CODEC, cdr, received, COLOR_ENCODINGS)


def depth(stamp: float, received: float = 100.0, width: int = 4, height: int = 3) -> RawImage:
    cdr = CODEC.encode(
        depth_image(CODEC, np.ones((height, width)), seconds_to_stamp(stamp), OPTICAL, "16UC1")
    )
    return read_image(CODEC, cdr, received, DEPTH_ENCODINGS)


def intrinsics(width: int = 4, height: int = 3, frame_id: str = OPTICAL) -> CameraIntrinsics:
    return CameraIntrinsics(
        width=width, height=height, fx=2.0, fy=2.0, cx=2.0, cy=1.5, frame_id=frame_id
    )


def test_read_image_keeps_bytes_and_decodes_the_header() -> None:
    pixels = np.arange(24, dtype=np.uint8).reshape(2, 4, 3)
    cdr = CODEC.encode(rgb_image(CODEC, pixels, {"sec": 12, "nanosec": 500_000_000}, "/cam"))
    image = read_image(CODEC, cdr, 7.0, COLOR_ENCODINGS)
    assert image.cdr == cdr
    assert image.received == 7.0
    assert (image.header.stamp, image.header.frame_id) == (12.5, "cam")
    assert (image.header.width, image.header.height, image.header.encoding) == (4, 2, "rgb8")


def test_read_image_refuses_garbage_and_wrong_kind() -> None:
    with pytest.raises(ValueError):
        read_image(CODEC, b"\x00\x01\x00\x00garbage", 0.0, COLOR_ENCODINGS)
    with pytest.raises(ValueError, match="encoding 'rgb8'"):
        read_image(CODEC, color(1.0).cdr, 0.0, DEPTH_ENCODINGS)


def test_read_compressed_takes_the_size_from_the_encoded_image() -> None:
    buffer = io.BytesIO()
    Image.new("RGB", (5, 3)).save(buffer, format="JPEG")
    message = compressed_image(
        CODEC, buffer.getvalue(), "rgb8; jpeg compressed bgr8", seconds_to_stamp(4.25), "/cam"
    )
    cdr = CODEC.encode(message)
    image = read_compressed(CODEC, cdr, 9.0)
    assert (image.cdr, image.received) == (cdr, 9.0)
    assert (image.header.stamp, image.header.frame_id) == (4.25, "cam")
    assert (image.header.width, image.header.height, image.header.encoding) == (5, 3, "jpeg")
    # Paired and captured like a raw colour image (same size as the depth and intrinsics).
    store = FrameStore(sync_tolerance_s=0.001)
    store.add_color(image)
    assert store.add_depth(depth(4.25, width=5)) is not None


def test_read_compressed_refuses_what_is_no_jpeg_or_png() -> None:
    not_an_image = compressed_image(CODEC, b"GIF89a", "gif", seconds_to_stamp(1.0), "cam")
    with pytest.raises(ValueError, match="neither JPEG nor PNG"):
        read_compressed(CODEC, CODEC.encode(not_an_image), 0.0)
    with pytest.raises(ValueError):
        read_compressed(CODEC, b"\x00\x01\x00\x00garbage", 0.0)
    buffer = io.BytesIO()
    Image.new("I;16", (5, 3)).save(buffer, format="PNG")
    depth_png = compressed_image(
        CODEC, buffer.getvalue(), "16UC1; png compressed mono16", seconds_to_stamp(1.0), "cam"
    )
    with pytest.raises(ValueError, match="is a depth image"):
        read_compressed(CODEC, CODEC.encode(depth_png), 0.0)


def test_pairs_form_when_stamps_agree() -> None:
    store = FrameStore(sync_tolerance_s=0.001)
    assert store.add_color(color(1.0)) is None
    pair = store.add_depth(depth(1.0005))
    assert pair is not None and store.latest() is pair
    assert (pair.color.header.encoding, pair.depth.header.encoding) == ("rgb8", "16UC1")
    assert pair.stamp == 1.0
    assert store.add_depth(depth(2.0)) is None  # no colour at 2.0 yet
    assert store.latest() is pair
    newer = store.add_color(color(2.0))
    assert newer is not None and newer.stamp == 2.0 and store.latest() is newer


def test_stamps_too_far_apart_do_not_pair() -> None:
    store = FrameStore(sync_tolerance_s=0.001)
    store.add_color(color(1.0))
    assert store.add_depth(depth(1.002)) is None
    assert store.latest() is None


def test_a_late_straggler_does_not_replace_a_newer_pair() -> None:
    store = FrameStore()
    store.add_color(color(1.0))
    store.add_color(color(2.0))
    newest = store.add_depth(depth(2.0))
    assert store.add_depth(depth(1.0)) is None
    assert store.latest() is newest


def test_freshness_uses_the_receive_time() -> None:
    clock = Clock()
    store = FrameStore(clock=clock)
    store.add_color(color(1.0, received=100.0))
    pair = store.add_depth(depth(1.0, received=100.5))
    clock.now = 102.4
    assert store.fresh(2.0) is pair  # completed at 100.5
    clock.now = 102.6
    assert store.fresh(2.0) is None
    assert store.wait_fresh(2.0, timeout_s=0.0) is None


def test_wait_fresh_wakes_when_a_pair_arrives() -> None:
    store = FrameStore()
    started = threading.Event()

    def publish() -> None:
        started.wait(5.0)
        store.add_color(color(1.0, received=store.clock()))
        store.add_depth(depth(1.0, received=store.clock()))

    thread = threading.Thread(target=publish)
    thread.start()
    started.set()
    pair = store.wait_fresh(2.0, timeout_s=5.0)
    thread.join(5.0)
    assert pair is not None and pair.stamp == 1.0


def test_problems_are_remembered_until_a_good_sample() -> None:
    store = FrameStore()
    store.note_problem("color", "bad encoding")
    assert store.problems() == {"color": "bad encoding"}
    store.add_color(color(1.0))
    assert store.problems() == {}


def tf_buffer() -> TfBuffer:
    tf = TfBuffer(tolerance_s=0.1)
    for stamp, x in ((0.9, 1.0), (1.1, 3.0)):
        tf.add(
            stamp,
            Transform(
                parent_frame="map",
                child_frame=OPTICAL,
                translation=Point3(x=x, y=0.0, z=0.0),
                rotation=Quaternion(),
            ),
            static=False,
        )
    return tf


def fresh_store(clock: Clock, **size: int) -> FrameStore:
    store = FrameStore(clock=clock)
    store.add_color(color(1.0, received=clock.now, **size))
    store.add_depth(depth(1.0, received=clock.now, **size))
    store.set_intrinsics(intrinsics())
    return store


def test_capture_looks_up_the_camera_at_the_image_stamp() -> None:
    clock = Clock()
    view = capture(fresh_store(clock), tf_buffer(), map_frame="map", max_age_s=2.0, wait_s=0.0)
    assert view.intrinsics == intrinsics()
    assert view.camera_to_map.parent_frame == "map"
    assert view.camera_to_map.child_frame == OPTICAL
    assert view.camera_to_map.translation.x == pytest.approx(2.0)  # halfway 0.9 -> 1.1
    assert view.base_in_map is None  # not asked for
    # A base frame TF does not link to the map: no base position, the capture still works.
    store = fresh_store(clock)
    view = capture(store, tf_buffer(), map_frame="map", max_age_s=2.0, wait_s=0.0, base_frame="b")
    assert view.base_in_map is None and view.camera_to_map.child_frame == OPTICAL


def capture_error(store: FrameStore, tf: TfBuffer | None = None) -> CaptureError:
    with pytest.raises(CaptureError) as info:
        capture(store, tf or tf_buffer(), map_frame="map", max_age_s=2.0, wait_s=0.0)
    return info.value


def test_capture_without_frames() -> None:
    store = FrameStore()
    store.note_problem("depth", "encoding 'rgb8' is not one of 16UC1, 32FC1")
    error = capture_error(store).error
    assert error.code is ErrorCode.NO_FRAME
    assert "no synchronized" in error.message and "depth: encoding 'rgb8'" in error.message


def test_capture_with_a_stale_frame() -> None:
    clock = Clock()
    store = fresh_store(clock)
    clock.now += 5.0
    error = capture_error(store).error
    assert error.code is ErrorCode.NO_FRAME and "5.0 s old" in error.message


def test_capture_without_camera_info() -> None:
    clock = Clock()
    store = FrameStore(clock=clock)
    store.add_color(color(1.0, received=clock.now))
    store.add_depth(depth(1.0, received=clock.now))
    error = capture_error(store).error
    assert error.code is ErrorCode.NO_FRAME and "camera_info" in error.message


def test_capture_with_mismatched_sizes() -> None:
    clock = Clock()
    store = fresh_store(clock)
    store.set_intrinsics(intrinsics(width=8, height=6))
    assert "camera_info is 8x6" in capture_error(store).error.message
    other = FrameStore(clock=clock)
    other.add_color(color(1.0, received=clock.now))
    other.add_depth(depth(1.0, received=clock.now, width=2, height=2))
    other.set_intrinsics(intrinsics())
    assert "depth image is 2x2" in capture_error(other).error.message


def test_capture_with_camera_info_of_another_frame() -> None:
    clock = Clock()
    store = fresh_store(clock)
    store.set_intrinsics(intrinsics(frame_id="camera_depth_optical_frame"))
    error = capture_error(store).error
    assert error.code is ErrorCode.NO_FRAME and "camera_depth_optical_frame" in error.message


def test_capture_without_tf_at_the_stamp() -> None:
    clock = Clock()
    error = capture_error(fresh_store(clock), TfBuffer()).error
    assert error.code is ErrorCode.TF_UNAVAILABLE and "unknown frame" in error.message
    stale = TfBuffer(tolerance_s=0.1)
    stale.add(
        0.5,
        Transform(
            parent_frame="map",
            child_frame=OPTICAL,
            translation=Point3(x=0.0, y=0.0),
            rotation=Quaternion(),
        ),
        static=False,
    )
    assert capture_error(fresh_store(clock), stale).error.code is ErrorCode.TF_UNAVAILABLE


def test_depth_for_box_crops_sends_whole_images_and_refuses_short_data() -> None:
    image = depth(1.0, width=40, height=30)
    inside = BBox(x_min=10.0, y_min=5.0, x_max=20.0, y_max=15.0)
    cdr, offset = depth_for_box(image, inside, margin=2)
    crop = CODEC.decode(cdr, IMAGE)
    assert offset == (8, 3) and (crop.width, crop.height) == (15, 15)
    # A box that misses the image: the whole image, no offset, for grounding to judge.
    outside = BBox(x_min=-9.0, y_min=5.0, x_max=-5.0, y_max=15.0)
    assert depth_for_box(image, outside, margin=2) == (image.cdr, None)
    # Data shorter than the header says: a clear error, not a crop of garbage.
    short = CODEC.build(
        IMAGE,
        {
            "header": {"frame_id": OPTICAL},
            "height": 30,
            "width": 40,
            "encoding": "16UC1",
            "step": 80,
            "data": [0] * 100,
        },
    )
    bad = read_image(CODEC, CODEC.encode(short), 1.0, DEPTH_ENCODINGS)
    with pytest.raises(ValueError, match="does not fit"):
        depth_for_box(bad, inside, margin=2)
