"""The simulated world: floor, walls, objects, robot start and camera, loaded from YAML.

Worlds ship as package data in ``sim_robot/worlds/<name>.yaml``; :func:`load_world` takes
either such a name or a path to a YAML file. The schema is documented in the package README.
All lengths are metres, angles radians, colours ``[r, g, b]`` with 0–255 channels. Part
positions are relative to their object's pose; a part's ``z`` is the elevation of its lowest
point (so parts stack by adding heights).
"""

from __future__ import annotations

import math
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, Literal, Self

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from shared.errors import all_errors

WORLDS_PACKAGE = "sim_robot"
WORLDS_DIR = "worlds"

Channel = Annotated[int, Field(ge=0, le=255)]
Colour = tuple[Channel, Channel, Channel]
Length = Annotated[float, Field(gt=0.0, allow_inf_nan=False)]
Coordinate = Annotated[float, Field(allow_inf_nan=False)]


class WorldError(ValueError):
    """A world file is missing, is not YAML, or does not fit the schema."""


class _Spec(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Pose(_Spec):
    """A planar pose on the floor."""

    x: Coordinate = 0.0
    y: Coordinate = 0.0
    yaw: Coordinate = 0.0


class BoxPart(_Spec):
    """An upright box, ``size`` = [x, y, z] extents in the part's own (yawed) axes."""

    shape: Literal["box"]
    size: tuple[Length, Length, Length]
    x: Coordinate = 0.0
    y: Coordinate = 0.0
    z: Coordinate = 0.0
    yaw: Coordinate = 0.0
    colour: Colour | None = None


class CylinderPart(_Spec):
    """An upright cylinder."""

    shape: Literal["cylinder"]
    radius: Length
    height: Length
    x: Coordinate = 0.0
    y: Coordinate = 0.0
    z: Coordinate = 0.0
    colour: Colour | None = None


class SpherePart(_Spec):
    """A sphere (``z`` is the elevation of its lowest point, like every part)."""

    shape: Literal["sphere"]
    radius: Length
    x: Coordinate = 0.0
    y: Coordinate = 0.0
    z: Coordinate = 0.0
    colour: Colour | None = None


Part = Annotated[BoxPart | CylinderPart | SpherePart, Field(discriminator="shape")]

_SINGLE_SHAPE_KEYS = ("shape", "size", "radius", "height", "z")


class WorldObject(_Spec):
    """A labelled object: one shape, or a compound of parts sharing one instance id."""

    label: str = Field(min_length=1)
    description: str = ""
    """What the object looks like, for the simulated VLM's replies."""
    pose: Pose = Field(default_factory=Pose)
    colour: Colour = (128, 128, 128)
    """Colour of every part that sets none of its own."""
    parts: list[Part] = Field(min_length=1)

    @model_validator(mode="before")
    @classmethod
    def _single_shape(cls, data: Any) -> Any:
        # `shape: box, size: [...]` on the object itself is shorthand for one part.
        if isinstance(data, dict) and "shape" in data:
            if "parts" in data:
                raise ValueError("give either `shape` (one part) or `parts`, not both")
            data = dict(data)
            data["parts"] = [{key: data.pop(key) for key in _SINGLE_SHAPE_KEYS if key in data}]
        return data

    def part_colour(self, part: BoxPart | CylinderPart | SpherePart) -> Colour:
        """Return the colour a part is drawn in."""
        return part.colour if part.colour is not None else self.colour


class Wall(_Spec):
    """A straight wall on the floor from ``start`` to ``end``."""

    start: tuple[Coordinate, Coordinate]
    end: tuple[Coordinate, Coordinate]
    height: Length = 2.5
    thickness: Length = 0.1
    colour: Colour = (205, 200, 190)

    @model_validator(mode="after")
    def _has_length(self) -> Self:
        if self.length <= 0.0:
            raise ValueError("wall start and end must differ")
        return self

    @property
    def length(self) -> float:
        """The wall's length along the floor."""
        return math.hypot(self.end[0] - self.start[0], self.end[1] - self.start[1])


class FloorPatch(_Spec):
    """A rectangle painted on the floor (road, lane marking, rug): colour only, not an obstacle."""

    min: tuple[Coordinate, Coordinate]
    max: tuple[Coordinate, Coordinate]
    colour: Colour

    @model_validator(mode="after")
    def _ordered(self) -> Self:
        if not (self.min[0] < self.max[0] and self.min[1] < self.max[1]):
            raise ValueError("patch min must be below max in x and y")
        return self


class Floor(_Spec):
    """The ground plane z = 0: a checkerboard of two colours (equal colours: plain) and patches.

    Patches are painted in list order (a later one covers an earlier one).
    """

    colour: Colour = (150, 150, 140)
    colour2: Colour = (130, 130, 122)
    tile: Length = 1.0
    patches: list[FloorPatch] = Field(default_factory=list)


# A TurtleBot3 Waffle (281 × 306 × 141 mm; base_link is on the wheel axle, 64 mm ahead of the
# body's centre) with its LiDAR on top and a camera bracket at the front.
WAFFLE_PARTS: tuple[BoxPart | CylinderPart | SpherePart, ...] = (
    BoxPart(shape="box", size=(0.281, 0.306, 0.1), x=-0.064, z=0.01),
    CylinderPart(
        shape="cylinder", radius=0.035, height=0.031, x=-0.064, z=0.11, colour=(25, 25, 25)
    ),
    BoxPart(shape="box", size=(0.03, 0.1, 0.1), x=0.06, z=0.11, colour=(25, 25, 25)),
)


class Ceiling(_Spec):
    """A flat ceiling over a rectangle (indoors: no sky above the walls); not an obstacle."""

    height: Length = 2.6
    min: tuple[Coordinate, Coordinate]
    max: tuple[Coordinate, Coordinate]
    colour: Colour = (238, 238, 234)

    @model_validator(mode="after")
    def _ordered(self) -> Self:
        if not (self.min[0] < self.max[0] and self.min[1] < self.max[1]):
            raise ValueError("ceiling min must be below max in x and y")
        return self


class RobotSpec(_Spec):
    """Where every robot starts (unless the process settings override it) and its body.

    The body is what *other* robots see of it (label, colour, parts like an object's, relative
    to base_link); a robot never renders itself.
    """

    start: Pose = Field(default_factory=Pose)
    label: str = Field(default="robot", min_length=1)
    description: str = "a small wheeled mobile robot"
    colour: Colour = (60, 62, 66)
    parts: list[Part] = Field(default_factory=lambda: list(WAFFLE_PARTS), min_length=1)

    def part_colour(self, part: BoxPart | CylinderPart | SpherePart) -> Colour:
        """Return the colour a body part is drawn in."""
        return part.colour if part.colour is not None else self.colour


class Mount(_Spec):
    """``camera_link`` on ``base_link``: position, then yaw about z, then pitch about y.

    Positive pitch tilts the camera down (ROS convention: rotation about +y).
    """

    x: Coordinate = 0.07
    y: Coordinate = 0.0
    z: Coordinate = 0.2
    yaw: Coordinate = 0.0
    pitch: Coordinate = 0.0


class DepthRange(_Spec):
    """Valid depth interval; anything outside reads 0 (invalid)."""

    min: Length = 0.1
    max: Length = 10.0

    @model_validator(mode="after")
    def _ordered(self) -> Self:
        if self.min >= self.max:
            raise ValueError("depth min must be below max")
        return self


class DepthNoise(_Spec):
    """RealSense-like depth artefacts (on top of the depth range); 0 switches a term off.

    * ``sigma_c``: Gaussian error with σ = sigma_c · z² metres (stereo depth error grows with
      z²: σ_z = z² · σ_disparity / (f_depth · baseline)).
    * ``baseline``: stereo baseline in metres; background pixels the second imager cannot see
      (a band left of every foreground edge, f · baseline · (1/z_far − 1/z_near) pixels wide)
      read 0.
    * ``edge_jump``, ``edge_dropout``: a pixel whose 3×3 neighbourhood spans a depth jump
      (max > (1 + edge_jump) · min) reads 0 with probability ``edge_dropout``.
    * ``dropout``: probability that any pixel reads 0.
    * ``seed``: the noise is a deterministic function of the seed and the sequence of frames.
    """

    sigma_c: float = Field(default=0.005, ge=0.0, le=1.0, allow_inf_nan=False)
    baseline: float = Field(default=0.05, ge=0.0, le=1.0, allow_inf_nan=False)
    edge_jump: Length = 0.1
    edge_dropout: float = Field(default=0.5, ge=0.0, le=1.0)
    dropout: float = Field(default=0.002, ge=0.0, le=1.0)
    seed: int = Field(default=0, ge=0)


class CameraSpec(_Spec):
    """The RGB-D camera: image size, intrinsics (``hfov`` or ``fx``…), mount, depth range, noise.

    With ``hfov`` the pixels are square and the principal point is the image centre. Depth is
    aligned to colour (same pixels, same intrinsics). Without ``noise`` the depth is ideal
    (like a Gazebo depth camera): exact inside the range, 0 outside it.
    """

    width: int = Field(default=640, gt=0, le=4096)
    height: int = Field(default=480, gt=0, le=4096)
    hfov: float | None = Field(default=None, gt=0.0, lt=math.pi)
    fx: Length | None = None
    fy: Length | None = None
    cx: Coordinate | None = None
    cy: Coordinate | None = None
    mount: Mount = Field(default_factory=Mount)
    depth: DepthRange = Field(default_factory=DepthRange)
    noise: DepthNoise | None = None

    @model_validator(mode="after")
    def _intrinsics_given_once(self) -> Self:
        if self.hfov is not None and self.fx is not None:
            raise ValueError("give either hfov or fx/fy, not both")
        if self.hfov is None and self.fx is None and self.fy is not None:
            raise ValueError("fy needs fx")
        return self

    @property
    def intrinsics(self) -> tuple[float, float, float, float]:
        """Return (fx, fy, cx, cy) in pixels (pixel centres at integer coordinates)."""
        if self.fx is not None:
            fx = self.fx
            fy = self.fy if self.fy is not None else self.fx
        else:
            # 60°-ish like a TurtleBot3 Waffle's camera when neither is given.
            hfov = self.hfov if self.hfov is not None else 1.085595
            fx = fy = (self.width / 2.0) / math.tan(hfov / 2.0)
        cx = self.cx if self.cx is not None else (self.width - 1) / 2.0
        cy = self.cy if self.cy is not None else (self.height - 1) / 2.0
        return fx, fy, cx, cy


class PaperResult(_Spec):
    """What the paper reports for a case (every point converted to this world's map frame)."""

    estimate: tuple[Coordinate, Coordinate] | None = None
    """The paper's estimated goal."""
    final_pose: tuple[Coordinate, Coordinate] | None = None
    """Where the paper's robot stopped (Exp. 2)."""
    error: float | None = Field(default=None, ge=0.0)
    """The paper's error (m): goal estimate to ground truth, or e_nav (Exp. 2)."""
    time_s: float | None = Field(default=None, ge=0.0)
    distance_m: float | None = Field(default=None, ge=0.0)
    reply: str | None = None


class Case(_Spec):
    """One evaluation case: a prompt from a start pose, its target and ground truth."""

    name: str = Field(min_length=1)
    prompt: str = Field(min_length=1)
    target: str = Field(min_length=1)
    """Label of the object meant (must be an object of the world)."""
    start: Pose
    goal: tuple[Coordinate, Coordinate]
    """Ground-truth goal in the map frame (what the paper measures its error against)."""
    standoff: float = Field(ge=0.0, allow_inf_nan=False)
    """The paper's δ for this target (m)."""
    paper: PaperResult = Field(default_factory=PaperResult)


class World(_Spec):
    """A whole simulated world."""

    name: str = Field(min_length=1)
    description: str = ""
    floor: Floor = Field(default_factory=Floor)
    background: Colour = (178, 204, 230)
    """Colour where a ray hits nothing (sky)."""
    walls: list[Wall] = Field(default_factory=list)
    ceiling: Ceiling | None = None
    objects: list[WorldObject] = Field(default_factory=list)
    robot: RobotSpec = Field(default_factory=RobotSpec)
    camera: CameraSpec = Field(default_factory=CameraSpec)
    cases: list[Case] = Field(default_factory=list)
    """Evaluation cases (the paper's table rows for the experiment worlds)."""

    @model_validator(mode="after")
    def _cases_consistent(self) -> Self:
        labels = {o.label for o in self.objects}
        names = [c.name for c in self.cases]
        if len(set(names)) != len(names):
            raise ValueError("case names must be unique")
        for case in self.cases:
            if case.target not in labels:
                raise ValueError(
                    f"case {case.name!r}: target {case.target!r} is not an object label "
                    f"({', '.join(sorted(labels)) or 'no objects'})"
                )
        return self

    def case(self, name: str) -> Case:
        """Return the evaluation case with this name."""
        for case in self.cases:
            if case.name == name:
                return case
        raise KeyError(f"world {self.name!r} has no case {name!r}")


def available_worlds() -> list[str]:
    """Return the names of the worlds shipped with the package."""
    folder = resources.files(WORLDS_PACKAGE).joinpath(WORLDS_DIR)
    return sorted(
        p.name.removesuffix(".yaml") for p in folder.iterdir() if p.name.endswith(".yaml")
    )


def load_world(spec: str) -> World:
    """Load a world by shipped name (``exp2_person_mailbox``) or from a YAML file path."""
    if spec.endswith((".yaml", ".yml")) or "/" in spec or "\\" in spec:
        path = Path(spec)
        try:
            text = path.read_text(encoding="utf-8")
        except OSError as exc:
            raise WorldError(f"cannot read world file {spec!r}: {exc.strerror or exc}") from None
        return parse_world(text, source=str(path))
    resource = resources.files(WORLDS_PACKAGE).joinpath(WORLDS_DIR, f"{spec}.yaml")
    if not resource.is_file():
        raise WorldError(
            f"unknown world {spec!r}; shipped worlds: {', '.join(available_worlds())} "
            "(or give a path to a .yaml file)"
        )
    return parse_world(resource.read_text(encoding="utf-8"), source=spec)


SAFE_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
"""libyaml's safe loader where PyYAML has it: the pure-Python scanner's cost grows with the
square of the nesting ("[" * 5000 took seconds), libyaml stops at 1000 levels."""
MAX_PROBLEMS = 20
"""Problems a WorldError names; aliases can repeat one bad part thousands of times."""


def parse_world(text: str, *, source: str = "<string>") -> World:
    """Parse and validate world YAML; raise :class:`WorldError` naming its problems."""
    try:
        data = yaml.load(text, Loader=SAFE_LOADER)
    except (yaml.YAMLError, ValueError, RecursionError) as exc:
        # PyYAML lets through int()'s refusal of a 5000-digit number and the RecursionError of
        # nesting deeper than its pure-Python composer recurses.
        raise WorldError(f"world {source}: not valid YAML: {exc}") from None
    if not isinstance(data, dict):
        raise WorldError(f"world {source}: the top level must be a mapping")
    try:
        return World.model_validate(data)
    except ValidationError as exc:
        problems = all_errors(exc, "(top)", limit=MAX_PROBLEMS)
        raise WorldError(f"world {source}: {problems}") from None
