"""The policy: every identity of a deployment and the grants it holds.

:func:`grants` is the one table, built from the robot list, that both routers enforce
(``tooling.access.routers`` turns it into their configuration); everything not granted is
denied. A grant names a role (:class:`Verb`) on keys, which must *include* a message's key
(``robots/*/status`` includes ``robots/bot1/status``, not ``**``); wildcards never match
verbatim chunks such as ``@adv`` (the bridge's latched caches), which are therefore granted by
name (:func:`latched_read`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from enum import StrEnum

from shared import keys
from shared.bus import latched_cache_key
from shared.settings import RobotConfig

COORDINATOR = "coordinator"
NAVIGATOR = "navigator"
GROUNDING = "grounding"
VLM = "vlm"
GATEWAY = "gateway"
CLIENT = "client"
"""Any other app: the public API of the README (submit, record, cancel, status, events)."""
TOOLS = "tools"
"""The evaluator and the benchmarks on a simulator: the public API, the simulator's keys and
the robots' action status (read only)."""
SIMULATOR = "sim_robot"
"""The simulator, standing in for every simulated robot and its bridge."""


BRIDGE_ROUTES = "@/*/@ros2_lv/**"
"""zenoh-bridge-ros2dds's liveliness tokens, one per route (``@/<zid>/@ros2_lv/<kind>/<name>``)."""


def bridge_identity(robot: str) -> str:
    """Return the identity of a robot's zenoh-bridge-ros2dds (``bridge-<robot>``)."""
    return f"bridge-{keys.chunk(robot)}"


class Verb(StrEnum):
    """What an identity may do on a key."""

    PUT = "put"
    SUBSCRIBE = "subscribe"
    QUERY = "query"
    ANSWER = "answer"
    TOKEN = "token"
    """Declare a liveliness token."""
    WATCH = "watch"
    """Ask for or subscribe to liveliness tokens."""


@dataclass(frozen=True)
class Grant:
    """One permission: ``identity`` may ``verb`` on each of ``keys``."""

    identity: str
    verb: Verb
    keys: tuple[str, ...]


def latched_read(key: str) -> tuple[str, str]:
    """Return the keys a reader of a latched topic queries: the key, and the bridge's cache."""
    return key, latched_cache_key(key)


def public_api(identity: str) -> list[Grant]:
    """Return the README's public API: submit, record, cancel, status, history, events,
    liveliness."""
    any_robot = keys.ANY
    return [
        Grant(
            identity,
            Verb.QUERY,
            (
                keys.requests(any_robot),
                keys.request(any_robot, keys.ANY),
                keys.request_cancel(any_robot, keys.ANY),
                keys.robot_status(any_robot),
                keys.request_history(any_robot),
                keys.memory(),
            ),
        ),
        Grant(identity, Verb.SUBSCRIBE, (keys.request_events(any_robot),)),
        Grant(identity, Verb.WATCH, (keys.alive(keys.ANY),)),
    ]


def own_token(identity: str, service: str) -> Grant:
    """Return the grant of a service's own liveliness tokens (``alive/<service>/*``)."""
    return Grant(identity, Verb.TOKEN, (keys.alive(service),))


def robot_side(identity: str, robot: RobotConfig) -> list[Grant]:
    """Return what a robot's bridge does: publish its topics, serve its latches and action."""
    rk = keys.robot_keys(robot)
    servers = [k for a in (rk.action, rk.spin) for k in (a.send_goal, a.cancel_goal, a.get_result)]
    latches = [k for key in rk.latched for k in latched_read(key)]
    return [
        Grant(identity, Verb.PUT, rk.published),
        Grant(identity, Verb.ANSWER, (*latches, *servers)),
    ]


def grants(robots: Sequence[RobotConfig], *, simulator: bool) -> list[Grant]:
    """Return every grant of a deployment serving ``robots`` (``simulator``: on the simulator)."""
    any_robot = keys.ANY
    out = [
        # coordinator: the public queryables and events; asks vlm, grounding and the navigator.
        Grant(
            COORDINATOR,
            Verb.ANSWER,
            (
                keys.requests(any_robot),
                keys.request(any_robot, keys.ANY),
                keys.request_cancel(any_robot, keys.ANY),
                keys.robot_status(any_robot),
                keys.request_history(any_robot),
                keys.memory(),
            ),
        ),
        Grant(COORDINATOR, Verb.PUT, (keys.request_events(any_robot), keys.vlm_cancel())),
        Grant(
            COORDINATOR,
            Verb.QUERY,
            (
                keys.vlm_locate(),
                keys.vlm_describe(),
                keys.vlm_choose(),
                keys.grounding_goal(),
                keys.navigate(any_robot),
                keys.nav_cancel(any_robot, keys.ANY),
                keys.spin(any_robot),
                keys.spin_cancel(any_robot, keys.ANY),
            ),
        ),
        Grant(
            COORDINATOR,
            Verb.SUBSCRIBE,
            (
                keys.nav_progress(any_robot, keys.ANY),
                keys.nav_result(any_robot, keys.ANY),
                keys.spin_progress(any_robot, keys.ANY),
                keys.spin_result(any_robot, keys.ANY),
            ),
        ),
        own_token(COORDINATOR, COORDINATOR),
        Grant(COORDINATOR, Verb.WATCH, (keys.alive(keys.ANY),)),
        # navigator: the only one that sends goals (and reads their results).
        Grant(
            NAVIGATOR,
            Verb.ANSWER,
            (
                keys.navigate(any_robot),
                keys.nav_cancel(any_robot, keys.ANY),
                keys.spin(any_robot),
                keys.spin_cancel(any_robot, keys.ANY),
            ),
        ),
        Grant(
            NAVIGATOR,
            Verb.PUT,
            (
                keys.nav_progress(any_robot, keys.ANY),
                keys.nav_result(any_robot, keys.ANY),
                keys.spin_progress(any_robot, keys.ANY),
                keys.spin_result(any_robot, keys.ANY),
            ),
        ),
        own_token(NAVIGATOR, NAVIGATOR),
        Grant(NAVIGATOR, Verb.WATCH, (keys.alive(keys.ANY),)),
        # grounding and vlm: their queryables.
        Grant(GROUNDING, Verb.ANSWER, (keys.grounding_goal(),)),
        own_token(GROUNDING, GROUNDING),
        Grant(GROUNDING, Verb.WATCH, (keys.alive(keys.ANY),)),
        Grant(VLM, Verb.ANSWER, (keys.vlm_locate(), keys.vlm_describe(), keys.vlm_choose())),
        Grant(VLM, Verb.SUBSCRIBE, (keys.vlm_cancel(),)),
        own_token(VLM, VLM),
        Grant(VLM, Verb.WATCH, (keys.alive(keys.ANY),)),
        # other apps.
        *public_api(GATEWAY),
        own_token(GATEWAY, GATEWAY),
        *public_api(CLIENT),
    ]
    for robot in robots:
        rk = keys.robot_keys(robot)
        a = rk.action
        status = latched_read(a.status)
        out += [
            Grant(
                COORDINATOR,
                Verb.SUBSCRIBE,
                (*rk.images, rk.camera_info, rk.tf, rk.tf_static, a.status),
            ),
            Grant(
                COORDINATOR,
                Verb.QUERY,
                (
                    *latched_read(rk.tf_static),
                    *latched_read(rk.camera_info),
                    *status,
                    a.cancel_goal,
                ),
            ),
            Grant(NAVIGATOR, Verb.SUBSCRIBE, (a.feedback, a.status, rk.spin.feedback)),
            Grant(NAVIGATOR, Verb.QUERY, (a.send_goal, a.get_result, a.cancel_goal, *status)),
            Grant(
                NAVIGATOR,
                Verb.QUERY,
                (rk.spin.send_goal, rk.spin.get_result, rk.spin.cancel_goal),
            ),
            Grant(GROUNDING, Verb.SUBSCRIBE, (rk.map,)),
            Grant(GROUNDING, Verb.QUERY, latched_read(rk.map)),
            # The chat page's camera view and map (only while a page watches them).
            Grant(GATEWAY, Verb.SUBSCRIBE, (rk.color, rk.map, rk.plan)),
            Grant(GATEWAY, Verb.QUERY, latched_read(rk.map)),
            *robot_side(bridge_identity(robot.name), robot),
            Grant(bridge_identity(robot.name), Verb.TOKEN, (BRIDGE_ROUTES,)),
        ]
    if simulator:
        out += [
            *(g for robot in robots for g in robot_side(SIMULATOR, robot)),
            Grant(
                SIMULATOR,
                Verb.ANSWER,
                tuple(k for r in robots for k in (keys.sim_pose(r.name), keys.sim_hide(r.name))),
            ),
            Grant(SIMULATOR, Verb.PUT, tuple(keys.sim_robot_state(r.name) for r in robots)),
            Grant(SIMULATOR, Verb.SUBSCRIBE, (keys.sim_robot_state(),)),
            own_token(SIMULATOR, SIMULATOR),
            # Its container's healthcheck (shared.health, as this identity) looks for them.
            Grant(SIMULATOR, Verb.WATCH, (keys.alive(SIMULATOR),)),
            *public_api(TOOLS),
            Grant(TOOLS, Verb.QUERY, (keys.sim_pose(any_robot), keys.sim_hide(any_robot))),
            Grant(TOOLS, Verb.SUBSCRIBE, (keys.sim_robot_state(),)),
            Grant(TOOLS, Verb.QUERY, tuple(k for r in robots for k in _status_of(r))),
            # Which ROS interfaces the bridges route (tests/integration/test_e2e_bridge_dds.py).
            Grant(TOOLS, Verb.WATCH, (BRIDGE_ROUTES,)),
        ]
    return out


def _status_of(robot: RobotConfig) -> tuple[str, str]:
    return latched_read(keys.robot_keys(robot).action.status)


def identities(robots: Sequence[RobotConfig], *, simulator: bool) -> list[str]:
    """Return every identity of a deployment, in a stable order."""
    return list(dict.fromkeys(g.identity for g in grants(robots, simulator=simulator)))
