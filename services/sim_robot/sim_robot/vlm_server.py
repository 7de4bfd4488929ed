"""Simulated VLM server: OpenAI-compatible and Ollama chat APIs answered from ground truth.

The vlm proxy sends the robot's RGB frame (a JPEG/PNG image) and ``Request: <user text>``.
This server finds the simulated frame the image came from (``FrameHistory.match``), chooses the
target class among the objects visible in it with a real sentence embedder (all-MiniLM-L6-v2,
``sim_robot.embedder``), and answers the way the configured model family does: a JSON object,
by default inside a ```json fence, with every visible instance of the target under the family's
key (``bbox_2d``; ``box_2d`` for Gemini) in its box convention (``settings.convention``, see
``shared.boxes``): Qwen2.5-VL absolute pixels of the ``smart_resize``'d input (the default),
Qwen3-VL 0-1000, Gemini [ymin, xmin, ymax, xmax] 0-1000, normalized 0-1, or source pixels.

Like a real model it can be wrong on purpose: ``box_jitter_px`` moves every box edge by Gaussian
noise (source pixels), ``miss_rate`` answers "not visible" for a visible target, both drawn from
one RNG seeded by ``seed``.

Target choice, per request:
  * every known class (the built-in ``DEFAULT_DESCRIPTIONS`` classes unless switched off,
    the labels in ``settings.descriptions`` and the labels visible in the frame) is scored by
    the best cosine similarity between the request and the class's phrases: the label,
    ``"label: description"`` and each comma/semicolon-separated phrase of its built-in and
    extra descriptions;
  * a class the request names as a word gets ``word_match_bonus`` on top;
  * a class named only as a spatial reference ("my father is next to a mailbox") is a landmark:
    it is cut out of the text, left out of the candidates and named in the reply instead;
  * below ``match_threshold`` nothing is chosen; a chosen class that is not visible gives
    ``found: false`` and a reply saying so.

Replies follow the paper's table and always name the target: "I have located the person." for a
direct request, "I found a mailbox." when asked to find one, "I found the person next to the
mailbox." with a landmark, the need met for a contextual request ("You can send the letter by
placing it in the mailbox."), else where it is ("I found a person on the left side of the
image."); several instances are counted, with the nearest one's side.

Routes: ``GET /v1/models``, ``POST /v1/chat/completions``, ``POST /api/chat`` and
``GET /api/tags`` (Ollama's native API), ``GET /health``.
"""

from __future__ import annotations

import base64
import binascii
import io
import json
import logging
import math
import re
import threading
import time
import uuid
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from datetime import UTC, datetime
from typing import Any, Literal, Self

import numpy as np
from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from PIL import Image, UnidentifiedImageError
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator
from starlette.exceptions import HTTPException as StarletteHTTPException

from shared.boxes import (
    QWEN_FACTOR,
    QWEN_MAX_PIXELS,
    QWEN_MIN_PIXELS,
    BoxConvention,
    BoxFrame,
    smart_resize,
)
from shared.messages import BBox
from sim_robot.embedder import FloatArray, SentenceEmbedder, get_embedder
from sim_robot.ground_truth import FrameHistory, GroundTruthFrame, VisibleObject, thumbnail

log = logging.getLogger(__name__)

DEFAULT_DESCRIPTIONS: dict[str, str] = {
    "person": "a person; a man or a male; a woman or a female; someone's father or mother; "
    "a human being",
    "mailbox": "a mailbox where letters are posted to send them",
    "bus stop": "a bus stop where people wait to catch a bus",
    "microwave": "a microwave oven to heat up food",
    "chair": "a chair to sit on",
    "table": "a table to put things on or to eat at",
    "sofa": "a sofa or couch to sit and relax on",
    "refrigerator": "a fridge that keeps food and drinks cold",
    "door": "a door to enter or leave a room",
    "bed": "a bed to sleep or lie down on",
    "tv": "a television screen to watch shows",
    "sink": "a sink with a tap to wash hands or dishes",
    "toilet": "a toilet in the bathroom",
    "trash can": "a trash can or bin to throw rubbish away",
    "potted plant": "a potted plant with green leaves",
    "bench": "a bench to sit on outdoors",
    "car": "a car parked or on the road",
    "dog": "a dog, a pet animal",
}
# A label right after one of these names a reference object, not the target.
_SPATIAL = (
    r"next to|near|nearby|beside|behind|in front of|close to|left of|right of|opposite|"
    r"across from|beneath|under|above"
)
_DETERMINER = r"(?:the|a|an|my|your|his|her|our|their|that|this)"
_DATA_URL = re.compile(r"^data:(image/[a-z0-9.+-]+)?(;[^,]*)?;base64,(.*)$", re.IGNORECASE | re.S)
_REQUEST_PREFIX = re.compile(r"^\s*request\s*:\s*", re.IGNORECASE)


DEFAULT_MODELS: dict[BoxConvention, str] = {
    BoxConvention.QWEN25: "qwen2.5-vl-7b-instruct",
    BoxConvention.QWEN3: "qwen3-vl-8b-instruct",
    BoxConvention.GEMINI: "gemini-2.5-flash",
    BoxConvention.NORMALIZED: "langnav-sim-normalized",
    BoxConvention.PIXELS: "langnav-sim-pixels",
}
"""The model each convention is served as by default: a name the vlm proxy guesses it from."""


class VlmServerSettings(BaseModel):
    """Settings of the simulated VLM server."""

    model_config = ConfigDict(extra="forbid")

    model: str | None = None
    """Served model id; unset means the convention's ``DEFAULT_MODELS`` entry."""
    convention: BoxConvention = BoxConvention.QWEN25
    """Box convention (and JSON key) of the answers."""
    box_jitter_px: float = Field(default=0.0, ge=0.0, allow_inf_nan=False)
    """Standard deviation of the Gaussian noise added to each box edge, in source pixels."""
    miss_rate: float = Field(default=0.0, ge=0.0, le=1.0)
    """Probability of answering "not visible" although the target is visible."""
    seed: int | None = Field(default=None, ge=0)
    """Seed of the jitter and miss draws; unset means a fresh one per server."""
    min_pixels: int = Field(default=QWEN_MIN_PIXELS, ge=QWEN_FACTOR * QWEN_FACTOR)
    max_pixels: int = Field(default=QWEN_MAX_PIXELS, ge=QWEN_FACTOR * QWEN_FACTOR)
    # Extra descriptive text per label (e.g. the world file's), added to the built-in one.
    descriptions: dict[str, str] = Field(default_factory=dict)
    builtin_descriptions: bool = True
    match_threshold: float = 0.38
    word_match_bonus: float = 0.25
    max_image_bytes: int = Field(default=20_000_000, ge=1)

    @field_validator("descriptions")
    @classmethod
    def _labels_not_blank(cls, value: dict[str, str]) -> dict[str, str]:
        if any(not label.strip() for label in value):
            raise ValueError("description labels must not be blank")
        return value

    @model_validator(mode="after")
    def _pixel_budget(self) -> Self:
        if self.min_pixels > self.max_pixels:
            raise ValueError("min_pixels must not exceed max_pixels")
        return self

    @property
    def served_model(self) -> str:
        """Return the model id requests must name."""
        return self.model if self.model is not None else DEFAULT_MODELS[self.convention]


# ---------------------------------------------------------------- OpenAI request models


class _Open(BaseModel):
    model_config = ConfigDict(extra="allow")


class ImageUrl(_Open):
    """The ``image_url`` object of an image content part."""

    url: str
    detail: str | None = None


class TextPart(_Open):
    """A text content part."""

    type: Literal["text"]
    text: str


class ImagePart(_Open):
    """An image content part."""

    type: Literal["image_url"]
    image_url: ImageUrl


class ChatMessage(_Open):
    """One chat message; content is a string or a list of parts."""

    role: Literal["system", "developer", "user", "assistant", "tool"]
    content: str | list[TextPart | ImagePart] | None = None


class ResponseFormat(_Open):
    """The ``response_format`` field: text, json_object or json_schema."""

    type: Literal["text", "json_object", "json_schema"]
    json_schema: dict[str, Any] | None = None


class ChatCompletionRequest(_Open):
    """The accepted subset of an OpenAI chat-completions request."""

    model: str
    messages: list[ChatMessage] = Field(min_length=1)
    response_format: ResponseFormat | None = None
    temperature: float | None = Field(default=None, ge=0.0, le=2.0)
    top_p: float | None = Field(default=None, ge=0.0, le=1.0)
    max_tokens: int | None = Field(default=None, ge=1)
    max_completion_tokens: int | None = Field(default=None, ge=1)
    n: int | None = Field(default=None, ge=1, le=1)
    stream: bool | None = None
    seed: int | None = None

    @property
    def constrained(self) -> bool:
        """Return whether the request holds the answer to JSON (any server's field for it)."""
        extra = self.model_extra or {}
        if extra.get("structured_outputs") or extra.get("guided_json"):
            return True
        return self.response_format is not None and self.response_format.type != "text"


class OllamaMessage(_Open):
    """One message of Ollama's ``/api/chat``: text content and base64 ``images``."""

    role: Literal["system", "user", "assistant", "tool"]
    content: str = ""
    images: list[str] | None = None


class OllamaChatRequest(_Open):
    """The accepted subset of an Ollama ``/api/chat`` request."""

    model: str
    messages: list[OllamaMessage] = Field(min_length=1)
    format: Literal["", "json"] | dict[str, Any] | None = None
    # Ollama streams unless told otherwise.
    stream: bool = True
    options: dict[str, Any] | None = None


# ---------------------------------------------------------------- pure parts


class ApiError(Exception):
    """An error answered as an OpenAI-style error body."""

    def __init__(self, status: int, code: str, message: str) -> None:
        super().__init__(message)
        self.status = status
        self.code = code
        self.message = message


def decode_data_url(url: str, max_bytes: int) -> np.ndarray:
    """Decode a base64 JPEG/PNG data URL into an H×W×3 uint8 RGB array."""
    match = _DATA_URL.match(url.strip())
    if match is None:
        raise ApiError(
            400,
            "invalid_image_url",
            "image_url.url must be a data URL (data:image/jpeg;base64,... or image/png); "
            "this server does not fetch remote images",
        )
    return decode_base64_image(match.group(3), max_bytes)


def decode_base64_image(data: str, max_bytes: int) -> np.ndarray:
    """Decode base64 JPEG/PNG bytes (Ollama's ``images`` entry) into an H×W×3 uint8 array."""
    if data.lstrip().startswith("data:"):
        return decode_data_url(data, max_bytes)
    try:
        raw = base64.b64decode(re.sub(r"\s+", "", data), validate=True)
    except (binascii.Error, ValueError) as exc:
        raise ApiError(400, "invalid_image", f"image data is not valid base64: {exc}") from exc
    if len(raw) > max_bytes:
        raise ApiError(400, "image_too_large", f"image is {len(raw)} bytes, limit {max_bytes}")
    try:
        with Image.open(io.BytesIO(raw)) as img:
            if img.format not in ("JPEG", "PNG"):
                raise ApiError(400, "invalid_image", f"image must be JPEG or PNG, got {img.format}")
            rgb = np.asarray(img.convert("RGB"), dtype=np.uint8)
    except (UnidentifiedImageError, OSError, Image.DecompressionBombError) as exc:
        raise ApiError(400, "invalid_image", f"image could not be decoded: {exc}") from exc
    return rgb


def split_user_message(request: ChatCompletionRequest) -> tuple[str, str]:
    """Return (image URL, request text) from the last user message."""
    user = next((m for m in reversed(request.messages) if m.role == "user"), None)
    if user is None:
        raise ApiError(400, "missing_user_message", "messages contain no user message")
    content = user.content
    parts: list[TextPart | ImagePart] = (
        []
        if content is None
        else [TextPart(type="text", text=content)]
        if isinstance(content, str)
        else content
    )
    images = [p.image_url.url for p in parts if isinstance(p, ImagePart)]
    texts = [p.text for p in parts if isinstance(p, TextPart)]
    if not images:
        raise ApiError(400, "missing_image", "the last user message has no image_url part")
    if len(images) > 1:
        raise ApiError(400, "too_many_images", f"expected one image, got {len(images)}")
    return images[0], _request_text(texts)


def split_ollama_message(request: OllamaChatRequest) -> tuple[str, str]:
    """Return (base64 image, request text) from the last user message of an Ollama chat."""
    user = next((m for m in reversed(request.messages) if m.role == "user"), None)
    if user is None:
        raise ApiError(400, "missing_user_message", "messages contain no user message")
    images = user.images or []
    if not images:
        raise ApiError(400, "missing_image", "the last user message has no images entry")
    if len(images) > 1:
        raise ApiError(400, "too_many_images", f"expected one image, got {len(images)}")
    return images[0], _request_text([user.content])


def _request_text(texts: Sequence[str]) -> str:
    text = _REQUEST_PREFIX.sub("", " ".join(t.strip() for t in texts)).strip()
    if not text:
        raise ApiError(400, "missing_text", "the last user message has no request text")
    return text


def match_frame(histories: Sequence[FrameHistory], rgb: np.ndarray) -> GroundTruthFrame | None:
    """Return the recorded frame ``rgb`` came from, best match across every history."""
    if len(histories) == 1:
        return histories[0].match(rgb)
    thumb = thumbnail(rgb)
    best: GroundTruthFrame | None = None
    best_diff = math.inf
    for history in histories:
        frame = history.match(rgb)
        if frame is None:
            continue
        diff = float(np.abs(frame.thumbnail - thumb).mean())
        if diff < best_diff:
            best, best_diff = frame, diff
    return best


def _label_pattern(label: str) -> str:
    words = [re.escape(w) for w in re.split(r"[\s_]+", label.strip()) if w]
    return r"\b" + r"[\s_-]+".join(words) + r"(?:s|es)?\b"


def _mentions(text: str, labels: Sequence[str]) -> tuple[set[str], dict[str, str], str]:
    """Return the labels named, those named as spatial references, and the text without those."""
    landmarks: dict[str, str] = {}
    residual = text
    for label in labels:
        pattern = _label_pattern(label)
        spatial = re.compile(rf"\b({_SPATIAL})\s+(?:{_DETERMINER}\s+)?{pattern}", re.IGNORECASE)
        hit = spatial.search(residual)
        if hit is not None:
            landmarks[label] = hit.group(1).lower()
            residual = spatial.sub(" ", residual)
    named = {lb for lb in labels if re.search(_label_pattern(lb), residual, re.IGNORECASE)}
    return named, landmarks, residual


def _spoken(label: str) -> str:
    return label.replace("_", " ")


def _article(label: str) -> str:
    return "an" if _spoken(label)[:1].lower() in "aeiou" else "a"


@dataclass(frozen=True)
class Choice:
    """The chosen target class (or none), its visible instances nearest first, and why."""

    target: str | None
    objects: tuple[VisibleObject, ...]
    score: float
    named: bool = False
    """The request names the target class (a direct request)."""
    landmark: tuple[str, str] | None = None
    """(label, preposition) of a visible reference object the request placed the target by."""

    @property
    def found(self) -> bool:
        """Return whether the target is visible."""
        return bool(self.objects)


class TargetChooser:
    """Choose the requested class among known and visible labels with sentence embeddings."""

    def __init__(self, embedder: Callable[[], SentenceEmbedder], settings: VlmServerSettings):
        self._embedder = embedder
        self._settings = settings
        self._builtin = DEFAULT_DESCRIPTIONS if settings.builtin_descriptions else {}
        self._cache: dict[str, FloatArray] = {}
        self._lock = threading.Lock()
        self._embedding = threading.Lock()
        """Held while missing labels are embedded, so they are embedded once."""

    def _phrases(self, label: str) -> list[str]:
        spoken = _spoken(label)
        phrases = [spoken]
        for description in (
            self._builtin.get(label, ""),
            self._settings.descriptions.get(label, ""),
        ):
            if description.strip():
                phrases.append(f"{spoken}: {description.strip()}")
                phrases += [p.strip() for p in re.split(r"[;,]", description) if p.strip()]
        return phrases

    def class_embeddings(self, labels: Sequence[str]) -> dict[str, FloatArray]:
        """Return each label's phrase embeddings (rows), computing and caching missing ones.

        A request that comes while the warm-up embeds the labels waits for its result rather
        than embedding them all again beside it: on a loaded machine the two computations
        slowed each other down until the first request outlived the client's timeout. The
        wait is bounded by that computation (pure numpy, no I/O).
        """
        with self._lock:
            cached = {lb: self._cache[lb] for lb in labels if lb in self._cache}
        if len(cached) == len(set(labels)):
            return cached
        with self._embedding:
            with self._lock:
                missing = [lb for lb in dict.fromkeys(labels) if lb not in self._cache]
            if missing:
                phrases = [self._phrases(lb) for lb in missing]
                flat = self._embedder().encode([p for ps in phrases for p in ps])
                start = 0
                with self._lock:
                    for label, ps in zip(missing, phrases, strict=True):
                        self._cache[label] = flat[start : start + len(ps)]
                        start += len(ps)
        with self._lock:
            return {lb: self._cache[lb] for lb in labels}

    def _scores(self, text: str, labels: Sequence[str]) -> dict[str, float]:
        query = self._embedder().encode([text])[0]
        embeddings = self.class_embeddings(labels)
        return {lb: float((embeddings[lb] @ query).max()) for lb in labels}

    def _best(self, text: str, candidates: Sequence[str], named: set[str]) -> tuple[str, float]:
        scores = self._scores(text, candidates)
        for label in named & set(scores):
            scores[label] += self._settings.word_match_bonus
        label = max(scores, key=lambda lb: scores[lb])
        return label, scores[label]

    def warm_up(self, visible: Sequence[str]) -> None:
        """Load the model and embed the known labels and ``visible`` ones (logged if it fails)."""
        try:
            self.class_embeddings(self._labels([lb for lb in visible if lb.strip()]))
        except Exception:
            log.exception("warming up the target chooser failed; requests will try again")

    def _labels(self, visible: Sequence[str]) -> list[str]:
        """Return the labels a request is matched against: the known ones, then ``visible``."""
        return list(dict.fromkeys([*self._builtin, *self._settings.descriptions, *visible]))

    def choose(self, text: str, visible: Sequence[VisibleObject]) -> Choice:
        """Pick the target class for ``text`` among the known and visible labels."""
        visible_labels = list(dict.fromkeys(o.label for o in visible if o.label.strip()))
        labels = self._labels(visible_labels)
        named, landmarks, residual = _mentions(text, labels)
        threshold = self._settings.match_threshold
        best_label: str | None = None
        best_score = -math.inf
        # Landmark reading first: the target is what remains once the references are cut out.
        candidates = [lb for lb in labels if lb not in landmarks or lb in named]
        if landmarks and candidates and residual.strip(" .,!?"):
            label, score = self._best(residual, candidates, named)
            if score >= threshold:
                best_label, best_score = label, score
            else:
                best_score = score
        if best_label is None:
            # Nothing else fits: a label named after "next to" was the target after all.
            named |= set(landmarks)
            landmarks = {}
            label, score = self._best(text, labels, named)
            best_score = max(best_score, score)
            if score >= threshold:
                best_label = label
        if best_label is None:
            return Choice(None, (), best_score)
        instances = tuple(
            sorted((o for o in visible if o.label == best_label), key=lambda o: o.distance_m)
        )
        visible_landmarks = [(lb, prep) for lb, prep in landmarks.items() if lb in visible_labels]
        return Choice(
            best_label,
            instances,
            best_score,
            named=best_label in named,
            landmark=visible_landmarks[0] if visible_landmarks else None,
        )


# ---------------------------------------------------------------- replies


@dataclass(frozen=True)
class Purpose:
    """How to tell a person that an object meets their need (a contextual request)."""

    reply: str
    """The sentence; ``{thing}`` is the object of the need named in the request."""
    things: tuple[str, ...] = ()
    """Words that may fill ``{thing}``."""
    otherwise: str = ""
    """The sentence when the request names none of ``things``."""


PURPOSES: dict[str, Purpose] = {
    "mailbox": Purpose(
        "You can send the {thing} by placing it in the mailbox.",
        ("letter", "parcel", "package", "postcard", "card", "mail"),
        "You can post your mail in the mailbox.",
    ),
    "microwave": Purpose(
        "You can heat up your {thing} in the microwave.",
        ("food", "meal", "lunch", "dinner", "breakfast", "soup", "coffee", "tea", "milk"),
        "You can heat it up in the microwave.",
    ),
    "refrigerator": Purpose(
        "You can keep your {thing} cold in the refrigerator.",
        ("food", "drink", "milk", "juice", "water", "beer", "leftover"),
        "You will find something cold in the refrigerator.",
    ),
    "bus stop": Purpose("You can catch a bus at the bus stop."),
    "chair": Purpose("You can sit on the chair."),
    "sofa": Purpose("You can sit and relax on the sofa."),
    "bench": Purpose("You can sit down on the bench."),
    "bed": Purpose("You can lie down on the bed."),
    "table": Purpose("You can put it on the table."),
    "sink": Purpose("You can wash your hands at the sink."),
    "toilet": Purpose("The toilet is right over there."),
    "trash can": Purpose("You can throw it away in the trash can."),
    "tv": Purpose("You can watch it on the tv."),
    "door": Purpose("You can leave the room through the door."),
}
_FIND = re.compile(r"\b(?:find|look for|looking for|search for|spot)\b", re.IGNORECASE)
_PLURALS = {"person": "people"}
_NUMBERS = ("no", "one", "two", "three", "four", "five", "six", "seven", "eight", "nine", "ten")


def _plural(label: str) -> str:
    spoken = _spoken(label)
    if spoken in _PLURALS:
        return _PLURALS[spoken]
    return spoken + ("es" if spoken.endswith(("s", "x", "z", "ch", "sh")) else "s")


def _count(n: int) -> str:
    return _NUMBERS[n] if n < len(_NUMBERS) else str(n)


def image_side(box: BBox, width: int) -> str:
    """Say where a box lies across the image: left side, centre or right side."""
    u = (box.x_min + box.x_max) / 2.0 / width
    if u < 0.4:
        return "on the left side of the image"
    if u > 0.6:
        return "on the right side of the image"
    return "in the centre of the image"


def _purpose_reply(label: str, text: str) -> str | None:
    purpose = PURPOSES.get(_spoken(label))
    if purpose is None:
        return None
    if not purpose.things:
        return purpose.reply
    words = "|".join(re.escape(t) for t in purpose.things)
    match = re.search(rf"\b({words})(?:s|es)?\b", text, re.IGNORECASE)
    return purpose.reply.format(thing=match.group(1).lower()) if match else purpose.otherwise


def compose_reply(text: str, choice: Choice, width: int) -> str:
    """Write the reply sentence the way the paper's VLM did, always naming the target."""
    if choice.target is None:
        return "I could not find anything in view that matches your request."
    spoken = _spoken(choice.target)
    if not choice.objects:
        return f"I cannot see {_article(choice.target)} {spoken}: it is not visible from here."
    count = len(choice.objects)
    side = image_side(choice.objects[0].bbox, width)
    several = f"{_count(count).capitalize()} {_plural(choice.target)} are in view"
    if choice.landmark is not None:
        label, preposition = choice.landmark
        reply = f"I found the {spoken} {preposition} the {_spoken(label)}."
        return reply if count == 1 else f"{reply} {several}; the nearest is {side}."
    if choice.named:
        verb = "found" if _FIND.search(text) else "have located"
        if count == 1:
            thing = f"{_article(choice.target)} {spoken}" if verb == "found" else f"the {spoken}"
            return f"I {verb} {thing}."
        return f"I {verb} {_count(count)} {_plural(choice.target)}; the nearest is {side}."
    purpose = _purpose_reply(choice.target, text)
    if purpose is not None:
        return purpose if count == 1 else f"{purpose} {several}; the nearest is {side}."
    if count == 1:
        return f"I found {_article(choice.target)} {spoken} {side}."
    return f"I found {_count(count)} {_plural(choice.target)}; the nearest is {side}."


# ---------------------------------------------------------------- answer


class Imperfection:
    """The seeded randomness of the simulated model: missed targets and jittered boxes."""

    def __init__(self, settings: VlmServerSettings) -> None:
        self._jitter_px = settings.box_jitter_px
        self._miss_rate = settings.miss_rate
        self._rng = np.random.default_rng(settings.seed)
        # A numpy Generator is not thread-safe; the endpoint runs in a thread pool.
        self._lock = threading.Lock()

    def missed(self) -> bool:
        """Draw whether this answer misses a visible target."""
        if self._miss_rate <= 0.0:
            return False
        with self._lock:
            return bool(self._rng.random() < self._miss_rate)

    def offsets(self) -> tuple[float, float, float, float]:
        """Draw the noise of one box's four edges, in source pixels."""
        if self._jitter_px <= 0.0:
            return (0.0, 0.0, 0.0, 0.0)
        with self._lock:
            a, b, c, d = (float(v) for v in self._rng.normal(0.0, self._jitter_px, 4))
        return (a, b, c, d)


def _box_in_image(
    box: tuple[float, float, float, float], width: int, height: int
) -> tuple[float, float, float, float]:
    """Order, clamp and widen a (jittered) box so it stays a real box of at least 1 pixel."""
    x1, x2 = sorted((min(max(box[0], 0.0), width), min(max(box[2], 0.0), width)))
    y1, y2 = sorted((min(max(box[1], 0.0), height), min(max(box[3], 0.0), height)))
    if x2 - x1 < 1.0:
        x1 = min(x1, width - 1.0)
        x2 = x1 + 1.0
    if y2 - y1 < 1.0:
        y1 = min(y1, height - 1.0)
        y2 = y1 + 1.0
    return (x1, y1, x2, y2)


def _written(value: float, convention: BoxConvention) -> float | int:
    # Half-up rounding, like a model naming a pixel (or a short decimal when normalized).
    return math.floor(value + 0.5) if convention.integral else round(value, 4)


def answer_json(
    choice: Choice,
    reply: str,
    frame: GroundTruthFrame,
    box_frame: BoxFrame,
    offsets: Callable[[], tuple[float, float, float, float]] | None = None,
) -> dict[str, Any]:
    """Build the answer object, boxes moved from frame pixels into ``box_frame``'s convention.

    ``box_frame`` is sized like the image as received, which may be a scaled copy of the frame.
    """
    sx = box_frame.width / frame.width
    sy = box_frame.height / frame.height
    key = box_frame.convention.key
    objects = []
    for o in choice.objects:
        box = (o.bbox.x_min * sx, o.bbox.y_min * sy, o.bbox.x_max * sx, o.bbox.y_max * sy)
        if offsets is not None:
            d = offsets()
            box = (box[0] + d[0], box[1] + d[1], box[2] + d[2], box[3] + d[3])
        values = box_frame.from_source(_box_in_image(box, box_frame.width, box_frame.height))
        objects.append({key: [_written(v, box_frame.convention) for v in values], "label": o.label})
    return {
        "target": choice.target,
        "found": choice.found,
        "reply": reply,
        "objects": objects,
    }


# ---------------------------------------------------------------- HTTP


def _is_ollama(request: Request) -> bool:
    return request.url.path.startswith("/api/")


def _error(request: Request, status: int, code: str, message: str) -> JSONResponse:
    """Answer an error in the shape of the API the route belongs to (OpenAI or Ollama)."""
    if _is_ollama(request):
        return JSONResponse(status_code=status, content={"error": message})
    error_type = "not_found_error" if status == 404 else "invalid_request_error"
    return JSONResponse(
        status_code=status,
        content={"error": {"message": message, "type": error_type, "code": code}},
    )


def _image_tokens(height: int, width: int, settings: VlmServerSettings) -> int:
    """Count Qwen2.5-VL's one token per 28×28 patch of the resized image (an approximation)."""
    try:
        h_res, w_res = smart_resize(
            height, width, QWEN_FACTOR, settings.min_pixels, settings.max_pixels
        )
    except ValueError:
        h_res, w_res = height, width  # an aspect ratio only Qwen2.5-VL refuses
    return max(1, h_res // QWEN_FACTOR) * max(1, w_res // QWEN_FACTOR)


@dataclass(frozen=True)
class _Answered:
    content: str
    choice: Choice
    prompt_tokens: int
    completion_tokens: int


def create_app(
    history_for: Callable[[], Sequence[FrameHistory]],
    settings: VlmServerSettings,
    chooser: TargetChooser | None = None,
) -> FastAPI:
    """Build the simulated VLM server answering from the frames ``history_for()`` returns.

    ``chooser`` defaults to one built from ``settings``; pass one to share its label
    embeddings between apps with the same descriptions.
    """
    app = FastAPI(title="langnav simulated VLM server", version="1")
    if chooser is None:
        chooser = TargetChooser(get_embedder, settings)
    imperfection = Imperfection(settings)
    model = settings.served_model
    created = int(time.time())

    @app.exception_handler(RequestValidationError)
    async def _invalid(request: Request, exc: RequestValidationError) -> JSONResponse:
        details = "; ".join(
            f"{'.'.join(str(p) for p in e.get('loc', ()))}: {e.get('msg', '')}"
            for e in exc.errors()
        )
        return _error(request, 400, "invalid_request", f"invalid chat request: {details}")

    @app.exception_handler(StarletteHTTPException)
    async def _http(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        return _error(request, exc.status_code, "http_error", str(exc.detail))

    @app.exception_handler(ApiError)
    async def _api_error(request: Request, exc: ApiError) -> JSONResponse:
        return _error(request, exc.status, exc.code, exc.message)

    def answer(rgb: np.ndarray, text: str, texts: Sequence[str], constrained: bool) -> _Answered:
        """Answer ``text`` about ``rgb`` from ground truth; ``texts`` are all message texts."""
        started = time.perf_counter()
        height, width = rgb.shape[:2]
        try:
            box_frame = BoxFrame(
                settings.convention,
                width,
                height,
                min_pixels=settings.min_pixels,
                max_pixels=settings.max_pixels,
            )
        except ValueError as exc:
            raise ApiError(400, "invalid_image", str(exc)) from exc
        frame = match_frame(history_for(), rgb)
        if frame is None:
            raise ApiError(
                422,
                "image_not_from_simulation",
                "the image is not from a recent simulated frame; this server can only "
                "answer about frames the simulator published",
            )
        choice = chooser.choose(text, frame.visible)
        if choice.found and imperfection.missed():
            choice = replace(choice, objects=())
        reply = compose_reply(text, choice, frame.width)
        payload = json.dumps(answer_json(choice, reply, frame, box_frame, imperfection.offsets))
        content = payload if constrained else f"```json\n{payload}\n```"
        embedder = get_embedder()
        prompt_tokens = _image_tokens(height, width, settings) + sum(
            embedder.count_tokens(t) for t in texts
        )
        log.info(
            "request %r -> target=%s found=%s score=%.3f in %.1f ms",
            text,
            choice.target,
            choice.found,
            choice.score,
            (time.perf_counter() - started) * 1000.0,
        )
        return _Answered(content, choice, prompt_tokens, embedder.count_tokens(content))

    def check_model(name: str, ollama: bool) -> None:
        if name != model:
            message = (
                f'model "{name}" not found, try pulling it first'
                if ollama
                else f"the model `{name}` does not exist"
            )
            raise ApiError(404, "model_not_found", message)

    @app.get("/health")
    def health() -> dict[str, str]:
        """Report that the server is up."""
        return {"status": "ok"}

    @app.get("/v1/models")
    def list_models() -> dict[str, Any]:
        """List the one served model in OpenAI's format."""
        return {
            "object": "list",
            "data": [{"id": model, "object": "model", "created": created, "owned_by": "langnav"}],
        }

    @app.get("/api/tags")
    def list_tags() -> dict[str, Any]:
        """List the one served model in Ollama's format."""
        modified = datetime.fromtimestamp(created, UTC).isoformat().replace("+00:00", "Z")
        return {
            "models": [
                {
                    "name": model,
                    "model": model,
                    "modified_at": modified,
                    "size": 0,
                    "digest": uuid.uuid5(uuid.NAMESPACE_URL, model).hex,
                    "details": {"format": "simulated", "family": settings.convention.value},
                }
            ]
        }

    # Sync endpoints: FastAPI runs them in its thread pool, so decoding and embedding never
    # block the event loop.
    @app.post("/v1/chat/completions")
    def chat_completions(body: ChatCompletionRequest) -> dict[str, Any]:
        """Answer a chat completion from the ground truth of the frame the image came from."""
        check_model(body.model, ollama=False)
        if body.stream:
            raise ApiError(400, "stream_unsupported", "streaming responses are not supported")
        url, text = split_user_message(body)
        rgb = decode_data_url(url, settings.max_image_bytes)
        texts = [
            m.content
            if isinstance(m.content, str)
            else " ".join(p.text for p in m.content or [] if isinstance(p, TextPart))
            for m in body.messages
        ]
        answered = answer(rgb, text, texts, body.constrained)
        return {
            "id": f"chatcmpl-{uuid.uuid4().hex}",
            "object": "chat.completion",
            "created": int(time.time()),
            "model": model,
            "choices": [
                {
                    "index": 0,
                    "message": {"role": "assistant", "content": answered.content},
                    "finish_reason": "stop",
                }
            ],
            "usage": {
                "prompt_tokens": answered.prompt_tokens,
                "completion_tokens": answered.completion_tokens,
                "total_tokens": answered.prompt_tokens + answered.completion_tokens,
            },
        }

    @app.post("/api/chat")
    def ollama_chat(body: OllamaChatRequest) -> dict[str, Any]:
        """Answer an Ollama chat request (``stream: false``) from ground truth."""
        started = time.perf_counter_ns()
        check_model(body.model, ollama=True)
        if body.stream:
            raise ApiError(
                400,
                "stream_unsupported",
                'streaming responses are not supported; send "stream": false',
            )
        image, text = split_ollama_message(body)
        rgb = decode_base64_image(image, settings.max_image_bytes)
        answered = answer(rgb, text, [m.content for m in body.messages], bool(body.format))
        total_ns = time.perf_counter_ns() - started
        return {
            "model": model,
            "created_at": datetime.now(UTC).isoformat().replace("+00:00", "Z"),
            "message": {"role": "assistant", "content": answered.content},
            "done_reason": "stop",
            "done": True,
            "total_duration": total_ns,
            "load_duration": 0,
            "prompt_eval_count": answered.prompt_tokens,
            "prompt_eval_duration": total_ns // 2,
            "eval_count": answered.completion_tokens,
            "eval_duration": total_ns - total_ns // 2,
        }

    return app
