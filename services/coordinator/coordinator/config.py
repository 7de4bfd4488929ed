"""Settings of the coordinator service (``LANGNAV_COORDINATOR_…``)."""

from __future__ import annotations

import os
from pathlib import Path

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict

from coordinator.core.book import BusyPolicy
from shared.messages import GroundingMethod
from shared.settings import RobotConfig, ZenohSettings, default_instance, default_robots


def default_journal_path() -> Path:
    """Return ``$XDG_STATE_HOME/langnav/coordinator/journal.sqlite3`` (``~/.local/state``)."""
    state = os.environ.get("XDG_STATE_HOME", "")
    # The XDG spec ignores a relative value.
    base = Path(state) if os.path.isabs(state) else Path.home() / ".local" / "state"
    return base / "langnav" / "coordinator" / "journal.sqlite3"


class CoordinatorSettings(BaseSettings):
    """Robots, time limits and bookkeeping of the coordinator."""

    model_config = SettingsConfigDict(env_prefix="LANGNAV_COORDINATOR_", extra="forbid")

    robots: list[RobotConfig] = Field(default_factory=default_robots)
    """Robots this coordinator serves requests for."""
    vlm_timeout_s: float = Field(default=60.0, gt=0)
    """Bound on the VLM proxy's locate answer."""
    grounding_timeout_s: float = Field(default=5.0, gt=0)
    """Bound on the grounding service's goal answer."""
    depth_margin_px: int = Field(default=8, ge=0)
    """Depth pixels sent to grounding beyond the box on each side: at least grounding's window
    radius (2 unless configured), which it checks."""
    navigate_timeout_s: float = Field(default=20.0, gt=0)
    """Bound on the navigator's accept/reject answer: above its send-goal, cancel and twice its
    status bounds (10 + 5 + 2 × 2 s), for a goal Nav2 did not answer is canceled and the robot
    asked before the navigator answers."""
    navigation_timeout_s: float = Field(default=1800.0, gt=0)
    """Longest wait for a navigation's result once the goal is accepted."""
    nav_cancel_timeout_s: float = Field(default=8.0, gt=0)
    """Bound on the navigator's answer to a cancel (above its own Nav2 cancel timeout)."""
    cancel_wait_s: float = Field(default=10.0, gt=0)
    """After canceling a navigation, how long to wait for the robot to confirm that the goal
    ended; past it the request fails ``stop_unconfirmed`` (the robot may still be moving)."""
    result_grace_s: float = Field(default=2.0, ge=0)
    """Once the robot's action status says the goal ended, how long to wait for the
    navigator's result (it carries Nav2's error code) before ending from the status alone."""
    stall_timeout_s: float = Field(default=10.0, gt=0)
    """A navigation with no word from the robot for this long gets a "not reporting" event."""
    first_frame_wait_s: float = Field(default=20.0, ge=0)
    """How long a request waits for a robot's first RGB-D pair (just after start-up)."""
    workers: int = Field(default=32, ge=1)
    """Threads running requests, all robots together; more requests wait for a free one."""
    frame_max_age_s: float = Field(default=2.0, gt=0)
    """A frame pair received longer ago than this is not used."""
    frame_wait_s: float = Field(default=1.0, ge=0)
    """How long capturing waits for a fresh frame pair before failing with ``no_frame``
    (once the robot has sent one: before its first, ``first_frame_wait_s``)."""
    frame_sync_tolerance_s: float = Field(default=0.001, ge=0)
    """RGB and depth images pair up when their stamps differ by at most this much."""
    tf_max_age_s: float = Field(default=0.2, ge=0)
    """How far a TF lookup may lie beyond a moving transform's samples (held, not extrapolated)."""
    tf_history_s: float = Field(default=10.0, gt=0)
    """How much /tf history is kept per edge."""
    progress_interval_s: float = Field(default=0.5, ge=0)
    """Minimum spacing of navigation progress events (2 Hz by default)."""
    journal_size: int = Field(default=200, ge=1)
    """Requests kept per robot, in memory and in the journal file (oldest finished ones are
    dropped first)."""
    journal_path: Path = Field(default_factory=default_journal_path)
    """The SQLite file (WAL mode) journaling every request and its events across restarts."""
    journal_max_age_s: float = Field(default=7 * 24 * 3600.0, gt=0)
    """Finished requests are forgotten by the journal file this long after they ended."""
    journal_fsync: bool = False
    """Sync the journal to the disk at each commit: survives a power cut, not only a crash of
    the coordinator, at a few ms per write instead of ~0.1 ms."""
    busy_policy: BusyPolicy = BusyPolicy.PREEMPT
    """What a request does when its robot is busy."""
    question_timeout_s: float = Field(default=120.0, gt=0)
    """How long a request asking the user (which of several alike, or whether) waits for the
    answer before it ends canceled."""
    max_choices: int = Field(default=4, ge=2)
    """Most instances of the target a question offers (the largest boxes)."""
    arrival_check: bool = True
    """After Nav2 succeeds, look again: is the target in front of the robot? (one more VLM
    call, and a description when it is not)."""
    arrival_tolerance_m: float = Field(default=1.0, ge=0)
    """On arrival the target counts as in front when its depth is at most the standoff plus
    this much."""
    reply_wait_s: float = Field(default=4.0, gt=0)
    """Longest a submission waits to answer an intent that makes no request (the robot's
    confirmation of a stop, a description of the view): below the gateway's query timeout."""
    grounding_method: GroundingMethod | None = None
    """Goal estimator asked of the grounding service; None: grounding's default (robust)."""
    search_step_deg: float = Field(default=60.0, gt=0, le=180)
    """How far the robot turns (Nav2's Spin) between two looks for what is not in view; a full
    turn is searched in ``ceil(360 / step)`` looks."""
    spin_timeout_s: float = Field(default=30.0, gt=0)
    """Nav2's time allowance of one turn, and the bound on waiting for its result."""
    memory_max_objects: int = Field(default=500, ge=1)
    """Most objects the object memory keeps (the oldest sightings go first)."""
    memory_merge_radius_m: float = Field(default=0.75, gt=0)
    """A sighting this close to a remembered object of its label is that object, seen again."""
    memory_view_range_m: float = Field(default=4.0, gt=0)
    """A remembered object this close in front of the camera that the VLM does not see is
    forgotten (contradicted)."""
    memory_observe_period_s: float = Field(default=60.0, ge=0)
    """While a robot is idle, ask the VLM what it sees (``vlm/describe``) this often and
    remember it; 0: never. Skipped while the robot has a request."""
    memory_sites: dict[str, str] = Field(default_factory=dict)
    """Robot → site: robots of one site (one map) share what they remember; unlisted robots
    are all of one site."""
    startup_query_timeout_s: float = Field(default=2.0, gt=0)
    """Bound on the start-up queries for the latched topics (tf_static, camera_info)."""
    instance: str = Field(default_factory=default_instance, pattern=r"^[A-Za-z0-9_.-]+$")
    """Instance name of the liveliness token ``langnav/v1/alive/coordinator/<instance>``."""
    log_level: str = "INFO"
    zenoh: ZenohSettings = Field(default_factory=ZenohSettings)
