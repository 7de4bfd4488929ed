"""Reading a VLM's answer text, whatever shape the model chose to write it in.

Accepted, in order of preference:
  * InternVL's grounding notation: ``<ref>label</ref><box>[[x1, y1, x2, y2], ...]</box>`` with
    optional ``Target:`` and ``Reply:`` lines;
  * the agreed JSON object ``{"target", "found", "reply", "objects": [{<box key>, "label"}]}``,
    bare, inside a ```json fence (closed or not) or surrounded by prose;
  * a bare list of ``{<box key>, "label"}`` (raw Qwen or Gemini grounding output), or one such
    object;
  * the same shapes written loosely: single quotes, trailing commas, Python's ``True``/``None``.

The box key may be ``bbox_2d`` (Qwen), ``box_2d`` (Gemini), ``bbox`` or ``box``: the numbers are
read in the configured convention whatever the key. A ``<think>…</think>`` block of a reasoning
model is skipped. Boxes stay in the model's numbers here; :mod:`vlm.core` maps them.
"""

from __future__ import annotations

import ast
import json
import logging
import re
import warnings
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

from pydantic import BaseModel, ConfigDict, ValidationError, model_validator

from shared.errors import first_error
from shared.messages import ErrorCode
from vlm.errors import VlmError, quote

log = logging.getLogger(__name__)

MAX_ANSWER_CHARS = 65536
"""Longer answers are refused unparsed (the answer we ask for is a few hundred characters)."""
BOX_KEYS = ("bbox_2d", "box_2d", "bbox", "box")
_MAX_JSON_STARTS = 64


@dataclass(frozen=True)
class AnswerObject:
    """One box of the answer, still in the model's numbers (its convention)."""

    label: str
    box: tuple[float, float, float, float]
    description: str | None = None


@dataclass(frozen=True)
class VlmAnswer:
    """The VLM's answer as parsed, before boxes are mapped to the source image."""

    target: str | None
    found: bool
    reply: str
    objects: tuple[AnswerObject, ...]
    selected: int | None = None
    """Index into ``objects`` of the instance the request's words pick, as the model said."""
    unmet: str | None = None


@dataclass(frozen=True)
class VlmChoice:
    """The VLM's answer to a choice among numbered options."""

    index: int | None
    reply: str


class _RawObject(BaseModel):
    model_config = ConfigDict(extra="ignore")

    box: tuple[float, float, float, float]
    label: str | None = None
    description: str | None = None

    @model_validator(mode="before")
    @classmethod
    def _any_box_key(cls, data: Any) -> Any:
        if isinstance(data, dict):
            key = next((k for k in BOX_KEYS if k in data), None)
            if key is None:
                raise ValueError(f"no box under any of {', '.join(BOX_KEYS)}")
            description = data.get("description")
            return {
                "box": data[key],
                "label": data.get("label"),
                # A model may write a number or a list here: words only, else none.
                "description": description if isinstance(description, str) else None,
            }
        return data


class _RawAnswer(BaseModel):
    model_config = ConfigDict(extra="ignore")

    target: str | None = None
    found: bool | None = None
    reply: str | None = None
    objects: list[Any] | None = None
    selected: Any = None
    unmet: Any = None


class _RawChoice(BaseModel):
    model_config = ConfigDict(extra="ignore")

    index: Any = None
    reply: str | None = None


_ANSWER_KEYS = frozenset({"target", "found", "reply", "objects", *BOX_KEYS})
_CHOICE_KEYS = frozenset({"index"})
_FENCE = re.compile(r"```[A-Za-z0-9_-]*[ \t]*\n?(.*?)(?:```|\Z)", re.DOTALL)
_THINK = re.compile(r"<think>.*?(?:</think>|\Z)", re.DOTALL | re.IGNORECASE)
_CLOSERS = {"{": "}", "[": "]"}
# A string literal (kept as is) or a JavaScript literal outside strings (made Python). A string
# left open runs to the end (the literal cannot parse anyway): tried again from each escaped
# quote inside it, a failing string cost the square of its length (seconds for 16 kB).
_JS_LITERAL = re.compile(
    r"(\"(?:\\.?|[^\"\\])*(?:\"|\Z)|'(?:\\.?|[^'\\])*(?:'|\Z))|\b(true|false|null)\b"
)
_PYTHON_OF = {"true": "True", "false": "False", "null": "None"}
# No part of these may scan past where its match must end (a tag's content has no "<", a line
# stays on its line, its text is taken whole and stripped after): on a run of one character
# (a model stuck on a token) a lazy scan to the end from every start cost the square of the
# answer's length, ~30 s for 64 kB of newlines; and an empty "Reply:" took the next line.
_REF_BOX = re.compile(r"(?:<ref>([^<]*)</ref>\s*)?<box>([^<]*)</box>", re.IGNORECASE)
_TARGET_LINE = re.compile(
    r"^(?:[^\S\n]|[*#-])*target\**[^\S\n]*:\**[^\S\n]*(.*)$", re.MULTILINE | re.IGNORECASE
)
_REPLY_LINE = re.compile(
    r"^(?:[^\S\n]|[*#-])*reply\**[^\S\n]*:\**[^\S\n]*(.*)$", re.MULTILINE | re.IGNORECASE
)
_SELECTED_LINE = re.compile(
    r"^(?:[^\S\n]|[*#-])*selected\**[^\S\n]*:\**[^\S\n]*(.*)$", re.MULTILINE | re.IGNORECASE
)
_UNMET_LINE = re.compile(
    r"^(?:[^\S\n]|[*#-])*unmet\**[^\S\n]*:\**[^\S\n]*(.*)$", re.MULTILINE | re.IGNORECASE
)


def normalize_label(label: str) -> str:
    """Lower-case a label and turn underscores and hyphens into single spaces."""
    return " ".join(label.lower().replace("_", " ").replace("-", " ").split())


def parse_answer(content: str) -> VlmAnswer:
    """Parse the VLM's answer text; raise :class:`VlmError` (VLM_BAD_ANSWER) if it has none."""
    _check_length(content)
    text = _THINK.sub("", content)
    if "<box>" in text.lower():
        return _parse_ref_boxes(text)
    value = _find_answer_value(text)
    if value is None:
        if _TARGET_LINE.search(text) and _REPLY_LINE.search(text):
            return _parse_ref_boxes(text)  # InternVL's form, with nothing to box
        raise VlmError(
            ErrorCode.VLM_BAD_ANSWER, f"VLM answer holds no answer JSON: {quote(content)}"
        )
    return _answer_of(value, content)


def _answer_of(value: dict[Any, Any] | list[Any], content: str) -> VlmAnswer:
    """Read an answer-shaped JSON value (``content`` is the text it came from, for errors)."""
    if isinstance(value, list):
        raw = _RawAnswer(objects=value)
    elif "objects" not in value and any(k in value for k in BOX_KEYS):
        raw = _RawAnswer(objects=[value])
    else:
        try:
            raw = _RawAnswer.model_validate(value)
        except ValidationError as exc:
            raise VlmError(
                ErrorCode.VLM_BAD_ANSWER,
                f"VLM answer has an invalid field ({first_error(exc, 'object')}): {quote(content)}",
            ) from None
    target = _clean(raw.target)
    objects: list[AnswerObject] = []
    kept: dict[int, int] = {}
    """Index in the model's list → index in ``objects`` (some are dropped)."""
    for index, item in enumerate(raw.objects or []):
        try:
            obj = _RawObject.model_validate(item)
        except ValidationError as exc:
            log.warning(
                "dropped object %d of the VLM answer: %s", index, first_error(exc, "object")
            )
            continue
        label = _clean(obj.label) or target
        if label is None:
            log.warning("dropped object %d of the VLM answer: it has no label", index)
            continue
        kept[index] = len(objects)
        objects.append(AnswerObject(label=label, box=obj.box, description=_clean(obj.description)))
    selected = _index(raw.selected)
    if target is None and objects:
        target = objects[0].label
    found = raw.found if raw.found is not None else bool(objects)
    return VlmAnswer(
        target=target,
        found=found,
        reply=(raw.reply or "").strip(),
        objects=tuple(objects),
        selected=kept.get(selected) if selected is not None else None,
        unmet=_clean(raw.unmet) if isinstance(raw.unmet, str) else None,
    )


def parse_choice(content: str) -> VlmChoice:
    """Parse the answer to a choice (``{"index", "reply"}``); raise VLM_BAD_ANSWER if none."""
    _check_length(content)
    value = _find_answer_value(_THINK.sub("", content), _CHOICE_KEYS)
    if not isinstance(value, dict):
        raise VlmError(
            ErrorCode.VLM_BAD_ANSWER, f"VLM answer holds no choice JSON: {quote(content)}"
        )
    raw = _RawChoice.model_validate(value)
    return VlmChoice(index=_index(raw.index), reply=(raw.reply or "").strip())


def _check_length(content: str) -> None:
    if len(content) > MAX_ANSWER_CHARS:
        raise VlmError(
            ErrorCode.VLM_BAD_ANSWER,
            f"VLM answer is {len(content)} characters long, more than {MAX_ANSWER_CHARS}: "
            f"{quote(content)}",
        )


def _index(value: Any) -> int | None:
    """Read an index a model wrote (``1``, ``"1"``, ``1.0``); None for null or anything else."""
    if isinstance(value, str) and value.strip().isdigit():
        return int(value.strip())
    if isinstance(value, float) and value.is_integer():
        value = int(value)
    if isinstance(value, int) and not isinstance(value, bool) and value >= 0:
        return value
    return None


def _parse_ref_boxes(text: str) -> VlmAnswer:
    """Read InternVL's ``Target:``/``Reply:`` lines and ``<ref>…</ref><box>…</box>`` pairs."""
    target_line = _TARGET_LINE.search(text)
    reply_line = _REPLY_LINE.search(text)
    target = _clean(target_line.group(1).strip().strip("\"'")) if target_line else None
    objects: list[AnswerObject] = []
    kept: dict[int, int] = {}
    """Index among the boxes written → index in ``objects`` (some are dropped)."""
    written = 0
    for index, match in enumerate(_REF_BOX.finditer(text)):
        label = _clean(match.group(1)) or target
        if label is None:
            log.warning("dropped <box> %d of the VLM answer: it has no <ref> label", index)
            written += 1
            continue
        for box in _boxes_in(match.group(2)):
            written += 1
            if box is None:
                log.warning("dropped <box> %d of the VLM answer: %r", index, match.group(2))
                continue
            kept[written - 1] = len(objects)
            objects.append(AnswerObject(label=label, box=box))
    if target is None and objects:
        target = objects[0].label
    reply = reply_line.group(1).strip().strip("\"'") if reply_line else ""
    selected_line = _SELECTED_LINE.search(text)
    unmet_line = _UNMET_LINE.search(text)
    selected = _index(selected_line.group(1).strip(" .")) if selected_line else None
    return VlmAnswer(
        target=target,
        found=bool(objects),
        reply=reply,
        objects=tuple(objects),
        selected=kept.get(selected) if selected is not None else None,
        unmet=_clean(unmet_line.group(1).strip().strip("\"'")) if unmet_line else None,
    )


def _boxes_in(text: str) -> Iterator[tuple[float, float, float, float] | None]:
    """Yield each [x1, y1, x2, y2] of ``[[...], [...]]`` or ``[...]`` (None for a bad one)."""
    value = next(_values_in(text.strip()), None)
    if isinstance(value, list) and value and not isinstance(value[0], list):
        value = [value]
    if not isinstance(value, list) or not value:
        yield None
        return
    for item in value:
        if (
            isinstance(item, list)
            and len(item) == 4
            and all(isinstance(v, int | float) and not isinstance(v, bool) for v in item)
        ):
            try:
                box = (float(item[0]), float(item[1]), float(item[2]), float(item[3]))
            except OverflowError:  # an int beyond any float
                box = None
            yield box
        else:
            yield None


def _find_answer_value(
    content: str, answer_keys: frozenset[str] = _ANSWER_KEYS
) -> dict[Any, Any] | list[Any] | None:
    """Return the first JSON (or loose literal) value in ``content`` shaped like an answer
    (a dict with one of ``answer_keys``, or a list of boxes)."""
    fenced = [m.group(1) for m in _FENCE.finditer(content)]
    budget = _LiteralBudget()
    for candidate in [*fenced, content]:
        for value in _values_in(candidate.strip(), budget):
            if isinstance(value, dict | list) and _is_answer_shaped(value, answer_keys):
                return value
    return None


@dataclass
class _LiteralBudget:
    """Characters the loose-literal fallback may still parse for one answer.

    ast costs ~1 ms per kB: tried from each of 64 openings of a 64 kB answer, seconds.
    """

    chars: int = 2 * MAX_ANSWER_CHARS


def _values_in(text: str, budget: _LiteralBudget | None = None) -> Iterator[Any]:
    """Yield the values found in ``text``, the outermost (earliest opening bracket) first."""
    budget = budget or _LiteralBudget()
    try:
        yield json.loads(text)
    except (ValueError, RecursionError):  # RecursionError: nested deeper than it recurses
        pass
    decoder = json.JSONDecoder()
    starts = [i for i, ch in enumerate(text) if ch in _CLOSERS][:_MAX_JSON_STARTS]
    for start in starts:
        try:
            yield decoder.raw_decode(text, start)[0]
            continue
        except (ValueError, RecursionError):
            pass
        # Loose literals (single quotes, trailing commas, true/True), from this opening bracket
        # to its last closer; tried before inner brackets so a nested box is not taken for
        # the whole answer.
        end = text.rfind(_CLOSERS[text[start]])
        if end <= start or end + 1 - start > budget.chars:
            continue
        budget.chars -= end + 1 - start
        try:
            yield _literal(text[start : end + 1])
        except (ValueError, TypeError, SyntaxError, MemoryError, RecursionError):
            continue


def _literal(text: str) -> Any:
    python = _JS_LITERAL.sub(lambda m: m.group(1) or _PYTHON_OF[m.group(2)], text)
    with warnings.catch_warnings():
        # A JSON escape such as "\/" is an invalid escape in Python: a warning, not an error.
        warnings.simplefilter("ignore")
        return ast.literal_eval(python)


def _is_answer_shaped(value: dict[Any, Any] | list[Any], answer_keys: frozenset[str]) -> bool:
    if isinstance(value, dict):
        return bool(answer_keys & value.keys())
    return all(isinstance(item, dict) and any(k in item for k in BOX_KEYS) for item in value)


def _clean(text: str | None) -> str | None:
    if text is None:
        return None
    stripped = text.strip()
    return None if stripped.lower() in ("", "null", "none") else stripped
