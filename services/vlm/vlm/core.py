"""The VLM proxy's pure logic: what to send for a frame and how the answer becomes a result.

Three calls, each a ``prepare_*`` (the request body for the configured backend, family and box
convention: :mod:`vlm.prompts`, :mod:`vlm.backends`) and a ``finish_*`` (the answer parsed by
:mod:`vlm.answers`, every box mapped from the model's convention to source-image pixels with
``shared.boxes.BoxFrame``, clamped to the image, degenerate ones dropped):

- locate (``prepare_call``/``finish_call``): which object a request means, every instance of
  it, the one its words pick and an attribute none has → ``LocateResult``;
- describe: every object in the frame and a sentence or two → ``SceneDescription``;
- choose (text only): which of some numbered options a request means → ``ChooseResult``.
"""

from __future__ import annotations

import base64
import io
import json
import logging
import math
import secrets
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from enum import StrEnum
from typing import Any, NamedTuple

import numpy as np
import numpy.typing as npt
import simplejpeg
from PIL import Image

from shared.boxes import BoxConvention, BoxFrame
from shared.messages import (
    BBox,
    ChooseResult,
    Detection,
    ErrorCode,
    LocateResult,
    SceneDescription,
)
from vlm.answers import AnswerObject, VlmAnswer, normalize_label, parse_answer, parse_choice
from vlm.backends import Backend, ChatRequest, Completion, build_body, read_completion
from vlm.errors import VlmError
from vlm.prompts import (
    CHOOSE_PROMPT,
    ModelFamily,
    answer_schema,
    choose_schema,
    choose_text,
    describe_prompt,
    describe_schema,
    system_prompt,
    user_text,
)

log = logging.getLogger(__name__)

MIN_BOX_SIDE_PX = 1.0
"""A box narrower or shorter than this (source pixels, after clamping) is degenerate."""


class ImageFormat(StrEnum):
    """How the frame is encoded for the VLM server."""

    JPEG = "jpeg"
    PNG = "png"


class ImageSize(NamedTuple):
    """Width and height in pixels."""

    width: int
    height: int


@dataclass(frozen=True)
class CallConfig:
    """Everything about the VLM server that shapes a call (from the settings)."""

    backend: Backend
    model: str
    family: ModelFamily
    convention: BoxConvention
    min_pixels: int
    max_pixels: int
    image_format: ImageFormat
    jpeg_quality: int
    max_tokens: int
    structured_output: bool
    extra_body: dict[str, Any]


@dataclass(frozen=True)
class EncodedImage:
    """A frame the robot already compressed (its image_transport JPEG or PNG) and its size."""

    data: bytes
    format: ImageFormat
    width: int
    height: int


Frame = npt.NDArray[np.uint8] | EncodedImage
"""What a call is about: H×W×3 RGB pixels to encode, or an image already encoded."""


@dataclass(frozen=True)
class PreparedCall:
    """A serialized request body and the box frame its answer will be read in."""

    body: bytes
    frame: BoxFrame
    """For a text-only call (choose), a frame of no image that no box is read in."""


def encode_image(pixels: npt.NDArray[np.uint8], fmt: ImageFormat, jpeg_quality: int) -> bytes:
    """Compress an H×W×3 uint8 RGB array as JPEG or PNG."""
    if pixels.ndim != 3 or pixels.shape[2] != 3 or pixels.dtype != np.uint8:
        raise ValueError(f"expected an H×W×3 uint8 RGB array, got {pixels.dtype} {pixels.shape}")
    if fmt is ImageFormat.JPEG:
        # libjpeg-turbo straight from the array, with the GIL released: Pillow copies the
        # frame into an Image first and holds the GIL while encoding, so concurrent requests
        # queued behind each other's encodes.
        return bytes(
            simplejpeg.encode_jpeg(
                np.ascontiguousarray(pixels),
                quality=jpeg_quality,
                colorspace="RGB",
                colorsubsampling="420",
            )
        )
    buffer = io.BytesIO()
    # Fastest zlib level: PNG is chosen for exactness, and the default level costs ~10x.
    Image.fromarray(pixels).save(buffer, format="PNG", compress_level=1)
    return buffer.getvalue()


def prepare_call(config: CallConfig, frame: Frame, text: str) -> PreparedCall:
    """Encode the frame and build the request body asking which object ``text`` refers to.

    An :class:`EncodedImage` goes to the server as it is, whatever ``image_format`` says:
    encoding it again would cost time and lose detail. Raise INVALID_REQUEST when the
    convention cannot describe this image (Qwen2.5-VL refuses aspect ratios above 200).
    """
    size = _size(frame)
    return _prepare_image_call(
        config,
        frame,
        system=system_prompt(
            config.family, config.convention, width=size.width, height=size.height
        ),
        text=user_text(text),
        schema=answer_schema(config.convention),
        schema_name="locate_answer",
    )


def prepare_describe(config: CallConfig, frame: Frame) -> PreparedCall:
    """Encode the frame and build the request body asking what it shows."""
    size = _size(frame)
    return _prepare_image_call(
        config,
        frame,
        system=describe_prompt(
            config.family, config.convention, width=size.width, height=size.height
        ),
        text="Describe what you see.",
        schema=describe_schema(config.convention),
        schema_name="scene_description",
    )


def prepare_choose(config: CallConfig, text: str, options: Sequence[str]) -> PreparedCall:
    """Build the text-only request body asking which of ``options`` ``text`` refers to."""
    request = ChatRequest(
        model=config.model,
        system=CHOOSE_PROMPT,
        text=choose_text(text, list(options)),
        image_b64=None,
        image_mime="",
        max_tokens=config.max_tokens,
        # Every family writes this small JSON; InternVL is only not held to a schema.
        schema=choose_schema() if config.structured_output and config.family.answers_json else None,
        schema_name="choice",
    )
    body = json.dumps(build_body(config.backend, request, config.extra_body)).encode()
    return PreparedCall(body=body, frame=BoxFrame(BoxConvention.PIXELS, 1, 1))


def _size(frame: Frame) -> ImageSize:
    if isinstance(frame, EncodedImage):
        return ImageSize(width=frame.width, height=frame.height)
    return ImageSize(width=int(frame.shape[1]), height=int(frame.shape[0]))


def _prepare_image_call(
    config: CallConfig,
    frame: Frame,
    *,
    system: str,
    text: str,
    schema: dict[str, Any],
    schema_name: str,
) -> PreparedCall:
    """Build a body carrying the frame's image; ``schema`` is sent when the config holds to it."""
    source = _size(frame)
    try:
        box_frame = BoxFrame(
            config.convention,
            source.width,
            source.height,
            min_pixels=config.min_pixels,
            max_pixels=config.max_pixels,
        )
    except ValueError as exc:
        raise VlmError(ErrorCode.INVALID_REQUEST, str(exc)) from None
    if isinstance(frame, EncodedImage):
        image, image_format = frame.data, frame.format
    else:
        image = encode_image(frame, config.image_format, config.jpeg_quality)
        image_format = config.image_format
    request = ChatRequest(
        model=config.model,
        system=system,
        text=text,
        image_b64=(slot := secrets.token_hex(16)),
        image_mime=f"image/{image_format.value}",
        max_tokens=config.max_tokens,
        schema=schema if config.structured_output and config.family.answers_json else None,
        schema_name=schema_name,
    )
    body = build_body(config.backend, request, config.extra_body)
    # The image goes in after serializing, in place of a random token: json.dumps would scan
    # its 100+ kB for characters to escape, and base64 has none.
    head, tail = json.dumps(body).encode().split(slot.encode(), 1)
    return PreparedCall(body=b"".join((head, base64.b64encode(image), tail)), frame=box_frame)


def finish_call(
    config: CallConfig, call: PreparedCall, data: Any, server_time_s: float
) -> LocateResult:
    """Read the server's decoded JSON response into a LocateResult in source pixels."""
    answer, completion = _read_answer(config, data)
    return locate_result(
        answer,
        frame=call.frame,
        model=completion.model or config.model,
        server_time_s=server_time_s,
    )


def finish_describe(
    config: CallConfig, call: PreparedCall, data: Any, server_time_s: float
) -> SceneDescription:
    """Read the server's response to a describe call: every valid box, whatever its label."""
    answer, completion = _read_answer(config, data)
    objects = [
        detection
        for obj in answer.objects
        if (detection := _detection(obj, call.frame)) is not None
    ]
    reply = answer.reply or (
        "I cannot make out anything in particular from here."
        if not objects
        else "I can see " + ", ".join(f"a {d.description or d.label}" for d in objects) + "."
    )
    return SceneDescription(
        objects=objects,
        reply=reply,
        model=completion.model or config.model,
        server_time_s=server_time_s,
    )


def finish_choose(
    config: CallConfig, data: Any, options: Sequence[str], server_time_s: float
) -> ChooseResult:
    """Read the server's response to a choose call; an index beyond the options is none."""
    completion = read_completion(config.backend, data)
    with _cut_noted(config, completion):
        choice = parse_choice(completion.content)
    index = choice.index
    if index is not None and index >= len(options):
        log.warning("the VLM chose option %d of %d: taken as none", index, len(options))
        index = None
    reply = choice.reply or (
        f"You mean the {options[index]}." if index is not None else "None of those fits."
    )
    return ChooseResult(
        index=index,
        reply=reply,
        model=completion.model or config.model,
        server_time_s=server_time_s,
    )


def _read_answer(config: CallConfig, data: Any) -> tuple[VlmAnswer, Completion]:
    completion = read_completion(config.backend, data)
    with _cut_noted(config, completion):
        return parse_answer(completion.content), completion


@contextmanager
def _cut_noted(config: CallConfig, completion: Completion) -> Iterator[None]:
    """Add to an unreadable answer's error that it was cut at ``max_tokens``, when it was."""
    log.debug("VLM answer: %r", completion.content)
    try:
        yield
    except VlmError as exc:
        if completion.truncated:
            raise VlmError(
                exc.code,
                f"{exc.message} (the answer was cut at max_tokens={config.max_tokens})",
            ) from None
        raise


def map_box(values: Sequence[float], frame: BoxFrame) -> BBox:
    """Convert a box from the frame's convention to source pixels and clamp it to the image.

    Raise ``ValueError`` saying why when the box is not finite, inverted, degenerate or
    entirely outside the image.
    """
    shown = [round(float(v), 3) for v in values]
    if not all(math.isfinite(float(v)) for v in values):
        raise ValueError(f"box {shown} has non-finite coordinates")
    x1, y1, x2, y2 = frame.to_source(values)
    if x2 <= x1 or y2 <= y1:
        order = (
            "ymin < ymax and xmin < xmax"
            if frame.convention is BoxConvention.GEMINI
            else ("x1 < x2 and y1 < y2")
        )
        raise ValueError(f"box {shown} is inverted or empty (needs {order})")
    width, height = float(frame.width), float(frame.height)
    x_min, x_max = (min(max(x, 0.0), width) for x in (x1, x2))
    y_min, y_max = (min(max(y, 0.0), height) for y in (y1, y2))
    if x_max <= x_min or y_max <= y_min:
        extent_x, extent_y = frame.extent
        raise ValueError(
            f"box {shown} lies outside the image (0-{extent_x:g} x 0-{extent_y:g} in the "
            f"{frame.convention.value} convention)"
        )
    if x_max - x_min < MIN_BOX_SIDE_PX or y_max - y_min < MIN_BOX_SIDE_PX:
        raise ValueError(f"box {shown} is smaller than {MIN_BOX_SIDE_PX:g} pixel once clamped")
    return BBox(x_min=x_min, y_min=y_min, x_max=x_max, y_max=y_max)


def _detection(obj: AnswerObject, frame: BoxFrame) -> Detection | None:
    """Map one answer box to source pixels; None (logged) when it is no usable box."""
    try:
        bbox = map_box(obj.box, frame)
    except ValueError as exc:
        log.warning("dropped a box of %r: %s", obj.label, exc)
        return None
    return Detection(label=obj.label, bbox=bbox, description=obj.description)


def locate_result(
    answer: VlmAnswer, *, frame: BoxFrame, model: str, server_time_s: float
) -> LocateResult:
    """Turn a parsed answer into a LocateResult: every valid box of the target, source pixels.

    ``selected`` follows the model's pick to its detection (None when that box was dropped);
    with one detection and nothing unmet it is 0.
    """
    detections: list[Detection] = []
    selected: int | None = None
    if answer.found and answer.target is not None:
        wanted = normalize_label(answer.target)
        for index, obj in enumerate(answer.objects):
            if normalize_label(obj.label) != wanted:
                log.debug("ignoring a box of %r: the target is %r", obj.label, answer.target)
                continue
            detection = _detection(obj, frame)
            if detection is None:
                continue
            if index == answer.selected:
                selected = len(detections)
            detections.append(detection)
    found = bool(detections)
    unmet = answer.unmet if found else None
    if unmet is not None:
        selected = None
    elif len(detections) == 1:
        selected = 0
    if found:
        reply = answer.reply or f"I have located the {answer.target}."
    elif answer.found:
        # The model claimed the object but gave no usable box: its reply would mislead.
        what = f"the {answer.target}" if answer.target else "what you asked for"
        reply = f"I could not locate {what} precisely in the image."
    else:
        what = f"The {answer.target} is" if answer.target else "What you asked for is"
        reply = answer.reply or f"{what} not visible from here."
    return LocateResult(
        found=found,
        target=answer.target,
        detections=detections,
        reply=reply,
        model=model,
        server_time_s=server_time_s,
        selected=selected,
        unmet=unmet,
    )
