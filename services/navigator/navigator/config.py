"""Settings of the navigator service (``LANGNAV_NAVIGATOR_…``)."""

from __future__ import annotations

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict

from shared.settings import RobotConfig, ZenohSettings, default_instance, default_robots


class NavigatorSettings(BaseSettings):
    """How the navigator reaches each robot's Nav2 and how long it waits for it."""

    model_config = SettingsConfigDict(env_prefix="LANGNAV_NAVIGATOR_", extra="forbid")

    robots: list[RobotConfig] = Field(default_factory=default_robots)
    """Robots whose ``NavigateToPose`` server this navigator drives."""
    send_goal_timeout_s: float = Field(default=10.0, gt=0)
    """How long Nav2 may take to accept or reject a goal."""
    result_timeout_s: float = Field(default=1800.0, gt=0)
    """How long a navigation may take before the goal is canceled and reported as a timeout."""
    result_retry_s: float = Field(default=1.0, gt=0)
    """Pause before asking for the result again after the bridge answered with an error."""
    cancel_timeout_s: float = Field(default=5.0, gt=0)
    """How long Nav2 may take to answer a cancel request."""
    status_timeout_s: float = Field(default=2.0, gt=0)
    """How long the robot's latched action status (GoalStatusArray) may take to answer."""
    status_grace_s: float = Field(default=2.0, gt=0)
    """How long a goal's result may lag behind the robot's status saying it ended; past it the
    result is reported from the status alone (Nav2's error code and message unknown)."""
    instance: str = Field(default_factory=default_instance, pattern=r"^[A-Za-z0-9_.-]+$")
    """Instance name of the liveliness token ``langnav/v1/alive/navigator/<instance>``."""
    log_level: str = "INFO"
    zenoh: ZenohSettings = Field(default_factory=ZenohSettings)
