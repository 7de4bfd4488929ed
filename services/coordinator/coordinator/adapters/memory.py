"""The object memory on the bus: sightings kept in the journal, the ``memory`` queryable, the
VLM asked which remembered object a request means, and an idle robot's slow look around.

Every object a request's VLM locates is remembered once grounding has placed it (with a small
JPEG of it); while a robot is idle, every ``memory_observe_period_s`` the VLM describes what it
sees (``vlm/describe``) and each object it names is grounded and remembered: one VLM call per
period and robot at most, none while the robot has a request. What changes is written to the
journal's ``objects`` table as it happens and read back at start-up.
"""

from __future__ import annotations

import base64
import logging
import threading
import time
from typing import Any

import numpy as np
import simplejpeg
from pydantic import ValidationError

from coordinator.adapters.grounding import ground
from coordinator.adapters.journal import RequestJournal
from coordinator.adapters.robot import RobotLink
from coordinator.config import CoordinatorSettings
from coordinator.core.frames import Capture, CaptureError, capture
from coordinator.core.memory import ObjectMemory, same_label
from shared import keys
from shared.bus import Bus, BusError, Query, query_model, reply_error, reply_model
from shared.errors import first_error
from shared.geometry import box_region
from shared.messages import (
    ChooseQuery,
    ChooseResult,
    DescribeQuery,
    Detection,
    ErrorCode,
    GoalEstimate,
    MemoryQuery,
    MemorySnapshot,
    RememberedObject,
    SceneDescription,
    decode,
    encode,
)
from shared.ros.cdr import crop_image
from shared.ros.codec import COMPRESSED_IMAGE, IMAGE, RosCodec
from shared.ros.images import image_to_array
from shared.runtime import Handles

log = logging.getLogger(__name__)

THUMBNAIL_PX = 96
"""Longest side of a remembered object's JPEG."""


def thumbnail(codec: RosCodec, view: Capture, detection: Detection) -> str | None:
    """Return a small JPEG (base64) of the detection's box in the colour image, or None."""
    header = view.pair.color.header
    region = box_region(detection.bbox, header.width, header.height, 0)
    try:
        if header.encoding == "jpeg":
            message = codec.decode(view.pair.color.cdr, COMPRESSED_IMAGE)
            pixels: Any = simplejpeg.decode_jpeg(bytes(message.data), colorspace="RGB")
            col0, row0, col1, row1 = region
            pixels = pixels[row0:row1, col0:col1]
        elif header.encoding == "png":
            return None  # no PNG decoder here; the object is remembered without a picture
        else:
            crop = crop_image(view.pair.color.cdr, region)
            pixels = image_to_array(codec.decode(crop, IMAGE))
    except (ValueError, RuntimeError) as exc:
        log.debug("no thumbnail of the %s: %s", detection.label, exc)
        return None
    step = max(1, -(-max(pixels.shape[:2]) // THUMBNAIL_PX))
    small = np.ascontiguousarray(pixels[::step, ::step, :3], dtype=np.uint8)
    if small.size == 0:
        return None
    jpeg = simplejpeg.encode_jpeg(small, quality=80, colorspace="RGB", colorsubsampling="420")
    return base64.b64encode(bytes(jpeg)).decode()


def _seen_at(link: RobotLink, view: Capture) -> float:
    """When ``view``'s frame came, in wall-clock seconds (its stamp is the robot's clock,
    simulated time on the simulator)."""
    return time.time() - max(0.0, link.frames.clock() - view.pair.received)


class MemoryKeeper:
    """The coordinator's object memory: kept, asked, looked after."""

    def __init__(self, bus: Bus, settings: CoordinatorSettings) -> None:
        self._bus = bus
        self._settings = settings
        self.memory = ObjectMemory(
            sites=settings.memory_sites,
            merge_radius_m=settings.memory_merge_radius_m,
            max_objects=settings.memory_max_objects,
        )
        self._codecs = {r.name: RosCodec(r.ros_distro) for r in settings.robots}
        self._journal: RequestJournal | None = None
        self._handles = Handles()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self, journal: RequestJournal | None, links: dict[str, RobotLink]) -> None:
        """Take back the journal's objects, serve ``memory``, start the idle observer."""
        self._journal = journal
        if journal is not None:
            self.memory.load(journal.objects())
        self._handles.add(self._bus.serve(keys.memory(), self._on_memory))
        if self._settings.memory_observe_period_s > 0:
            self._thread = threading.Thread(
                target=self._observe_idle, args=(links,), name="coordinator-memory", daemon=True
            )
            self._thread.start()

    def close(self, timeout_s: float = 5.0) -> None:
        """Stop the observer and undeclare the queryable."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout_s)
        self._handles.close()

    # ------------------------------------------------------------ sightings

    def remember(
        self, link: RobotLink, view: Capture, detection: Detection, estimate: GoalEstimate
    ) -> RememberedObject:
        """Remember a located object where grounding placed it."""
        kept, dropped = self.memory.observe(
            link.name,
            detection.label,
            estimate.target,
            description=detection.description,
            seen_at=_seen_at(link, view),
            thumbnail_jpeg=thumbnail(self._codecs[link.name], view, detection),
        )
        self._keep([kept], dropped)
        return kept

    def contradict(self, link: RobotLink, view: Capture, label: str) -> list[str]:
        """Forget the objects of ``label`` this view should show and did not; return their ids."""
        gone = self.memory.contradicted(
            link.name,
            label,
            view.camera_to_map,
            view.intrinsics,
            max_range_m=self._settings.memory_view_range_m,
            before=_seen_at(link, view),
        )
        if gone:
            log.info("%s: forgot %d %s no longer where they were seen", link.name, len(gone), label)
            self._keep([], gone)
        return gone

    def observe(self, link: RobotLink, view: Capture, request_id: str) -> SceneDescription:
        """Ask the VLM what ``view`` shows and remember each object it names (raises BusError)."""
        scene = query_model(
            self._bus,
            keys.vlm_describe(),
            SceneDescription,
            view.pair.color.cdr,
            attachment=encode(
                DescribeQuery(request_id=request_id, compressed=link.config.color_compressed)
            ),
            timeout=self._settings.vlm_timeout_s,
            service="vlm",
        )
        for detection in scene.objects:
            try:
                estimate = ground(self._bus, self._settings, link, view, detection, request_id)
            except (BusError, ValueError) as exc:
                log.debug("%s: the %s seen is not placed: %s", link.name, detection.label, exc)
                continue
            self.remember(link, view, detection, estimate)
        return scene

    def recall(
        self, link: RobotLink, request_id: str, text: str, target: str | None
    ) -> RememberedObject | None:
        """Return the remembered object ``text`` asks for, or None.

        ``target`` (what the VLM called the request's target) naming a remembered label picks
        it at once; otherwise the VLM chooses among the remembered labels (``vlm/choose``).
        """
        options = self.memory.labels(link.name)
        if not options:
            return None
        if target is not None:
            named = [o for o in options if same_label(o.label, target)]
            if named:
                return named[0]
        try:
            chosen = query_model(
                self._bus,
                keys.vlm_choose(),
                ChooseResult,
                encode(
                    ChooseQuery(
                        request_id=request_id, text=text, options=[o.label for o in options]
                    )
                ),
                timeout=self._settings.vlm_timeout_s,
                service="vlm",
            )
        except BusError as exc:
            log.warning("%s: the VLM could not match the memory: %s", link.name, exc.error.message)
            return None
        if chosen.index is None or chosen.index >= len(options):
            return None
        return options[chosen.index]

    def _keep(self, kept: list[RememberedObject], forgotten: list[str]) -> None:
        if self._journal is not None:
            self._journal.keep_objects(kept, forgotten)

    # ------------------------------------------------------------ queryable, idle looks

    def _on_memory(self, query: Query) -> None:
        try:
            asked = decode(MemoryQuery, query.payload) if query.payload else MemoryQuery()
        except ValidationError as exc:
            reply_error(
                query, ErrorCode.INVALID_REQUEST, f"invalid MemoryQuery: {first_error(exc)}"
            )
            return
        reply_model(query, MemorySnapshot(objects=self.memory.objects(asked.robot)))

    def _observe_idle(self, links: dict[str, RobotLink]) -> None:
        period = self._settings.memory_observe_period_s
        count = 0
        while not self._stop.wait(period):
            for link in links.values():
                if self._stop.is_set() or link.book.active() is not None:
                    continue  # busy: its requests look for themselves
                count += 1
                try:
                    view = capture(
                        link.frames,
                        link.tf,
                        map_frame=link.config.map_frame,
                        max_age_s=self._settings.frame_max_age_s,
                        wait_s=0.0,
                        base_frame=link.config.base_frame,
                    )
                    scene = self.observe(link, view, f"observe-{count}")
                except (CaptureError, BusError) as exc:
                    log.debug("%s: no idle look: %s", link.name, exc)
                    continue
                except Exception:
                    log.exception("%s: the idle look failed", link.name)
                    continue
                log.debug("%s: idle look: %s", link.name, [o.label for o in scene.objects])
