"""World files and evaluation cases files: a valid value or their own error, never a crash.

Inputs are the shipped files damaged line by line and character by character, YAML made of
the pieces parsers trip on, and plain noise. What parses must survive a dump and a reload.
"""

from __future__ import annotations

import tempfile
from importlib import resources
from pathlib import Path
from typing import Any

import yaml
from hypothesis import example, given, settings
from hypothesis import strategies as st

from evaluator.cases import CaseFile, CaseFileError, load_cases
from sim_robot.core.world import MAX_PROBLEMS, World, WorldError, available_worlds, parse_world

FUZZ = settings.get_profile("langnav-fuzz")

WORLD_TEXTS = [
    resources.files("sim_robot").joinpath("worlds", f"{name}.yaml").read_text(encoding="utf-8")
    for name in available_worlds()
]
CASES_DIR = Path(__file__).resolve().parents[2] / "services" / "evaluator" / "cases"
CASES_TEXTS = [path.read_text(encoding="utf-8") for path in sorted(CASES_DIR.glob("*.yaml"))]

_PIECES = [
    "\n",
    "  ",
    "- ",
    ": ",
    "{",
    "}",
    "[",
    "]",
    ",",
    "'",
    '"',
    "&a ",
    "*a",
    "!!binary ",
    "!!python/object:os.system ",
    "? ",
    "~",
    ".nan",
    "-.inf",
    "1e999",
    "0x1F",
    "2026-12-18",
    "1" * 5000,
    "[" * 3000,
    "\t",
    "\x00",
    "\ufeff",
    "name",
    "objects",
    "parts",
    "shape: box",
    "cases",
    "start",
]


@st.composite
def damaged(draw: st.DrawFn, texts: list[str]) -> str:
    """A shipped file with lines dropped, repeated or cut, and pieces put in."""
    lines = draw(st.sampled_from(texts)).splitlines(keepends=True)
    for _ in range(draw(st.integers(1, 4))):
        at = draw(st.integers(0, max(len(lines) - 1, 0)))
        how = draw(st.sampled_from(["drop", "repeat", "cut", "insert", "truncate"]))
        if how == "drop" and lines:
            del lines[at]
        elif how == "repeat" and lines:
            lines.insert(at, lines[at])
        elif how == "cut" and lines:
            line = lines[at]
            lines[at] = line[: draw(st.integers(0, len(line)))]
        elif how == "insert" and lines:
            line = lines[at]
            col = draw(st.integers(0, len(line)))
            lines[at] = line[:col] + draw(st.sampled_from(_PIECES)) + line[col:]
        elif how == "truncate":
            del lines[at:]
    return "".join(lines)


def _yaml_like() -> st.SearchStrategy[str]:
    return st.lists(st.sampled_from(_PIECES) | st.text(max_size=3), max_size=30).map("".join)


def _texts(shipped: list[str]) -> st.SearchStrategy[str]:
    return st.one_of(st.sampled_from(shipped), damaged(shipped), _yaml_like(), st.text())


def _dumped(model: World | CaseFile) -> str:
    dumper = getattr(yaml, "CSafeDumper", yaml.SafeDumper)  # libyaml's: ten times faster
    return yaml.dump(model.model_dump(mode="json"), Dumper=dumper, allow_unicode=True)


# ---------------------------------------------------------------- worlds


def _world_or_error(text: str) -> World | None:
    try:
        return parse_world(text, source="fuzz.yaml")
    except WorldError as exc:
        assert str(exc).startswith("world fuzz.yaml: ")
        assert str(exc).count("; ") <= MAX_PROBLEMS  # the list of problems is bounded
        return None


@FUZZ
@given(text=_texts(WORLD_TEXTS))
@example(text="name: w\nobjects: " + "[" * 5000).via("deeper than PyYAML recurses")
@example(text="name: " + "1" * 5000).via("more digits than int() takes")
@example(
    text="name: w\nobjects:\n  - {label: a, parts: &p ["
    + ", ".join(["{shape: box, size: [1, 1, -1]}"] * 40)
    + "]}\n"
    + "  - {label: a, parts: *p}\n" * 40
).via("an alias repeating one bad part 1600 times")
def test_any_world_text_is_a_world_or_a_world_error(text: str) -> None:
    world = _world_or_error(text)
    if world is not None:
        assert parse_world(_dumped(world)) == world


# ---------------------------------------------------------------- cases


def _cases_or_error(data: bytes) -> CaseFile | None:
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "cases.yaml"
        path.write_bytes(data)
        try:
            return load_cases(path)
        except CaseFileError as exc:
            assert str(exc).startswith(f"{path}: ")
            return None


def _encoded(text: str) -> bytes:
    return text.encode("utf-8", "surrogatepass")


@FUZZ
@given(
    data=st.one_of(
        _texts(CASES_TEXTS).map(_encoded),
        st.binary(max_size=40),
        st.sampled_from(CASES_TEXTS).map(lambda t: t.encode("utf-16")),
    )
)
@example(data=b"\xff\xfe\x00name: x").via("not UTF-8")
@example(data=b"cases: " + b"[" * 5000).via("deeper than PyYAML recurses")
@example(data=b"name: " + b"1" * 5000).via("more digits than int() takes")
@example(
    data=b"name: x\ncases: [{id: a, prompt: p, start: {x: 0, y: 0}, target: t, "
    b"ground_truth: {x: .nan, y: 0}, standoff_m: 0}]"
).via("a ground truth of NaN")
def test_any_cases_file_is_cases_or_a_cases_file_error(data: bytes) -> None:
    cases = _cases_or_error(data)
    if cases is None:
        return
    assert _cases_or_error(_encoded(_dumped(cases))) == cases
    assert all(_finite(case.model_dump()) for case in cases.cases)


def _finite(value: Any) -> bool:
    if isinstance(value, float):
        return value == value and abs(value) != float("inf")
    if isinstance(value, dict):
        return all(_finite(v) for v in value.values())
    return True
