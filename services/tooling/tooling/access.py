"""Who may do what on the bus: identities, their grants, and the routers' access control.

Every process authenticates to the router with a user name and password (Zenoh's
``transport/auth/usrpwd``); the router's ``access_control`` then allows each identity exactly
the grants below and denies everything else (``default_permission: deny``). One table, built
here from the robot list, feeds both routers: ``python -m tooling.router`` (``make run``, the
end-to-end tests) and zenohd (compose), through :func:`router_config`.

Zenoh checks a message twice, from the router's side: as it comes in from its sender
(``ingress``) and as it goes out to each receiver (``egress``). A grant names the role and
:data:`VERB_MESSAGES` turns it into both halves, so a forged message is refused at the sender,
and a receiver hears only what it may: a put from the coordinator reaches the gateway because
the coordinator may publish the key *and* the gateway may subscribe to it. Rule keys must
*include* a message's key (``robots/*/status`` includes ``robots/bot1/status``, not ``**``), and
wildcards never match verbatim chunks such as ``@adv`` (the bridge's latched caches), which are
therefore granted by name.

``python -m tooling.access generate`` writes a deployment's folder: ``router.json5``,
``users.txt`` (the router's ``user:password`` dictionary), one ``<identity>.password`` per
identity (made once, kept on later runs) and, given the bridge's configuration, each robot's
``bridge-<namespace>.json5`` with its credentials. ``python -m tooling.access table`` prints the
README's permission table.

A second router (a robot's own, a GPU host's) meshes with the edge box's (:class:`MeshedRouter`):
the identities it serves log in to it instead, it logs in to the edge box's router as
``router-<name>``, and each router keeps its own deny-by-default access control, granting the
other router's session exactly the grants of the identities behind it (:func:`meshed_grants`).
"""

from __future__ import annotations

import argparse
import json
import os
import secrets
from collections.abc import Collection, Iterable, Mapping, Sequence
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path
from typing import Any

import zenoh
from pydantic import BaseModel, ConfigDict, Field, TypeAdapter, field_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from shared import keys
from shared.bus import latched_cache_key
from shared.settings import RobotConfig, default_robots, read_password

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
ROUTER_CONFIG = "router.json5"
DICTIONARY = "users.txt"


def bridge_identity(robot: str) -> str:
    """Return the identity of a robot's zenoh-bridge-ros2dds (``bridge-<robot>``)."""
    return f"bridge-{keys.chunk(robot)}"


def password_file(folder: Path, identity: str) -> Path:
    """Return where ``identity``'s password is kept in a credentials folder."""
    return folder / f"{keys.chunk(identity)}.password"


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


VERB_MESSAGES: dict[Verb, tuple[tuple[str, tuple[str, ...]], ...]] = {
    # A declared publisher only sends once it hears of a subscriber (the bridge's do).
    Verb.PUT: (("ingress", ("put",)), ("egress", ("declare_subscriber",))),
    Verb.SUBSCRIBE: (("ingress", ("declare_subscriber",)), ("egress", ("put",))),
    Verb.QUERY: (("ingress", ("query",)), ("egress", ("reply", "declare_queryable"))),
    Verb.ANSWER: (("ingress", ("declare_queryable", "reply")), ("egress", ("query",))),
    Verb.TOKEN: (("ingress", ("liveliness_token",)),),
    Verb.WATCH: (
        ("ingress", ("liveliness_query", "declare_liveliness_subscriber")),
        ("egress", ("liveliness_token",)),
    ),
}
"""The Zenoh ACL messages and flows each verb needs, seen from the router."""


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


def access_control(
    granted: Sequence[Grant], *, subjects: Mapping[str, dict[str, Any]] | None = None
) -> dict[str, Any]:
    """Return a router's ``access_control`` section: deny all but the ``granted``.

    Each identity is a subject matched by its user name, unless ``subjects`` says otherwise
    (a meshed router's edge router, matched by its Zenoh ID: it does not log in there).
    """
    merged: dict[tuple[str, str, str], dict[str, None]] = {}
    for grant in granted:
        for flow, messages in VERB_MESSAGES[grant.verb]:
            for message in messages:
                merged.setdefault((grant.identity, flow, message), {}).update(
                    dict.fromkeys(grant.keys)
                )
    rules: list[dict[str, Any]] = []
    owned: dict[str, list[str]] = {}
    for (identity, flow, message), key_exprs in merged.items():
        rule_id = f"{identity}.{flow}.{message}"
        owned.setdefault(identity, []).append(rule_id)
        rules.append(
            {
                "id": rule_id,
                "messages": [message],
                "flows": [flow],
                "permission": "allow",
                "key_exprs": list(key_exprs),
            }
        )
    matched = subjects or {}
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": [{"id": name, **matched.get(name, {"usernames": [name]})} for name in owned],
        "policies": [
            {"id": name, "subjects": [name], "rules": rule_ids} for name, rule_ids in owned.items()
        ],
    }


def router_config(
    granted: Sequence[Grant],
    *,
    listen: Sequence[str],
    dictionary_file: str,
    zid: str | None = None,
    connect: Sequence[str] = (),
    login: tuple[str, str] | None = None,
    subjects: Mapping[str, dict[str, Any]] | None = None,
) -> dict[str, Any]:
    """Return a whole router configuration: endpoints, authentication and access control.

    ``zid``: the router's fixed Zenoh ID; ``connect`` and ``login`` (user, password): the
    router it meshes with and how it authenticates there.
    """
    usrpwd: dict[str, str] = {"dictionary_file": dictionary_file}
    if login is not None:
        usrpwd |= {"user": login[0], "password": login[1]}
    return {
        "mode": "router",
        **({"id": zid} if zid is not None else {}),
        "listen": {"endpoints": list(listen)},
        **({"connect": {"endpoints": list(connect)}} if connect else {}),
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "transport": {"auth": {"usrpwd": usrpwd}},
        "access_control": access_control(granted, subjects=subjects),
    }


# ---------------------------------------------------------------- routers meshed with the edge's


class MeshedRouter(BaseModel):
    """A router meshed with the edge box's: a robot's own, or a GPU host's.

    The ``identities`` it serves log in to it, not to the edge box's router (their passwords
    are in its dictionary only); it connects to the edge box's router (``connect``) and logs
    in there as :func:`router_identity`.
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    name: str = Field(min_length=1)
    identities: tuple[str, ...] = Field(min_length=1)
    listen: tuple[str, ...] = ("tcp/0.0.0.0:7447",)
    connect: tuple[str, ...] = Field(min_length=1)
    """The edge box's router, as this router reaches it."""
    dictionary_file: str | None = None
    """Its user dictionary's path as this router sees it; None: the file written here."""

    @field_validator("name")
    @classmethod
    def _chunk(cls, name: str) -> str:
        return keys.chunk(name)


EDGE_ROUTER = "edge-router"
"""The edge box's router, as a meshed router's access control names it."""
EDGE_ZID = "router.zid"
"""The edge box's router's Zenoh ID, in the credentials folder: made once, kept."""


def router_identity(name: str) -> str:
    """Return the identity a meshed router logs in to the edge box's router as."""
    return f"router-{keys.chunk(name)}"


def meshed_file(folder: Path, name: str) -> Path:
    """Return where a meshed router's configuration is written."""
    return folder / f"{router_identity(name)}.json5"


def meshed_grants(
    everyone: Sequence[Grant], served: Collection[str], peers: Mapping[str, Collection[str]]
) -> list[Grant]:
    """Return the grants one router of a mesh enforces: those of the identities it ``served``,
    and for each peer router every grant of the identities reached through it, as its own.

    A router so trusts each peer with exactly what lives behind that peer: a meshed router's
    session may publish a camera only if it serves that robot's bridge.
    """
    out = [g for g in everyone if g.identity in served]
    for peer, behind in peers.items():
        out += [Grant(peer, g.verb, g.keys) for g in everyone if g.identity in behind]
    return out


def _mesh_placement(everyone: Collection[str], meshed: Sequence[MeshedRouter]) -> set[str]:
    """Check that meshed routers serve known identities, none twice; return those they serve."""
    names = [router.name for router in meshed]
    if len(set(names)) != len(names):
        raise ValueError(f"two meshed routers have the same name: {names}")
    placed: dict[str, str] = {}
    for router in meshed:
        for identity in router.identities:
            if identity not in everyone:
                raise ValueError(f"meshed router {router.name}: no identity {identity!r} here")
            if identity in placed:
                raise ValueError(
                    f"{identity!r} is behind two routers: {placed[identity]}, {router.name}"
                )
            placed[identity] = router.name
    return set(placed)


def write_credentials(
    folder: Path, names: Iterable[str], spare: Iterable[str] = (), *, dictionary: str = DICTIONARY
) -> Path:
    """Give every identity a password in ``folder`` (kept if it has one); write the dictionary
    of ``names`` (``spare`` ones get a password file only, for a file compose mounts anyway).

    The folder is private to its owner (0700): it is the boundary. The files in it are
    readable (0644) because compose bind-mounts each one into a container whose unprivileged
    user is not the host user that made it. Returns the dictionary's path.
    """
    folder.mkdir(parents=True, exist_ok=True)
    folder.chmod(0o700)
    lines = []
    for name in dict.fromkeys([*names, *spare]):
        path = password_file(folder, name)
        if not path.is_file() or not path.read_text().strip():
            _write(path, secrets.token_urlsafe(32) + "\n")
    for name in names:
        lines.append(f"{name}:{read_password(password_file(folder, name))}\n")
    path = folder / dictionary
    _write(path, "".join(lines))
    return path


def _write(path: Path, text: str) -> None:
    # Written aside and renamed: a reader never sees half a file.
    partial = path.with_name(path.name + ".partial")
    fd = os.open(partial, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
    with os.fdopen(fd, "w") as f:
        f.write(text)
    os.chmod(partial, 0o644)
    partial.replace(path)


def bridge_file(folder: Path, robot: RobotConfig) -> Path:
    """Return where a robot's bridge configuration is written: ``bridge-<namespace>.json5``,
    named by what compose's bridge is told (a namespace ``lab/tb3`` makes ``bridge-lab/tb3``)."""
    namespace = robot.bridge_namespace.strip("/")
    try:
        parts = [keys.chunk(part) for part in namespace.split("/")]
    except ValueError:
        parts = []
    if not parts or any(part in (".", "..") for part in parts):
        raise ValueError(f"robot {robot.name}: no file name for namespace {namespace!r}")
    return folder / f"bridge-{namespace}.json5"


def bridge_config(base: Path, robot: RobotConfig, password: str) -> dict[str, Any]:
    """Return the bridge configuration ``base`` with ``robot``'s bridge credentials added.

    Zenoh reads ``base`` (JSON5) and the result keeps what differs from Zenoh's defaults, so
    the bridge sees ``base`` exactly as written, plus ``transport/auth/usrpwd``.
    """
    conf = zenoh.Config.from_file(str(base))
    conf.insert_json5("transport/auth/usrpwd/user", json.dumps(bridge_identity(robot.name)))
    conf.insert_json5("transport/auth/usrpwd/password", json.dumps(password))
    changed = _changed(json.loads(str(conf)), json.loads(str(zenoh.Config())))
    assert isinstance(changed, dict)  # the credentials at least
    return changed


_SAME = object()


def _changed(value: Any, default: Any) -> Any:
    """Return the parts of ``value`` that differ from ``default`` (``_SAME`` if none)."""
    if isinstance(value, dict) and isinstance(default, dict):
        parts = {k: c for k, v in value.items() if (c := _changed(v, default.get(k))) is not _SAME}
        return parts or _SAME
    return _SAME if value == default else value


def write_deployment(
    folder: Path,
    robots: Sequence[RobotConfig],
    *,
    simulator: bool,
    listen: Sequence[str],
    dictionary_file: str | None = None,
    bridge_base: Path | None = None,
    meshed: Sequence[MeshedRouter] = (),
) -> Path:
    """Write credentials and the router configuration into ``folder``; return the config's path.

    ``dictionary_file``: the dictionary's path as the router sees it (inside its container);
    the file written here by default. ``bridge_base``: also write each robot's bridge
    configuration (:func:`bridge_file`) from this one. ``meshed``: routers meshed with this
    one, each written as :func:`meshed_file` with its own dictionary (``users-<name>.txt``);
    this router then has a fixed Zenoh ID (:data:`EDGE_ZID`), by which they know it.
    """
    everyone = grants(robots, simulator=simulator)
    names = identities(robots, simulator=simulator)
    elsewhere = _mesh_placement(names, meshed)
    peers = {router_identity(r.name): r.identities for r in meshed}
    served = [name for name in names if name not in elsewhere]
    dictionary = write_credentials(folder, [*served, *peers], identities(robots, simulator=True))
    zid = _edge_zid(folder) if meshed else None
    config = router_config(
        meshed_grants(everyone, served, peers),
        listen=listen,
        dictionary_file=dictionary_file or str(dictionary.resolve()),
        zid=zid,
    )
    path = folder / ROUTER_CONFIG
    _write(path, json.dumps(config, indent=2) + "\n")
    for router in meshed:
        own = write_credentials(folder, router.identities, dictionary=f"users-{router.name}.txt")
        identity = router_identity(router.name)
        behind_edge = [name for name in names if name not in router.identities]
        meshed_config = router_config(
            meshed_grants(everyone, router.identities, {EDGE_ROUTER: behind_edge}),
            listen=router.listen,
            dictionary_file=router.dictionary_file or str(own.resolve()),
            connect=router.connect,
            login=(identity, read_password(password_file(folder, identity))),
            subjects={EDGE_ROUTER: {"zids": [zid]}},
        )
        _write(meshed_file(folder, router.name), json.dumps(meshed_config, indent=2) + "\n")
    if bridge_base is not None:
        for robot in robots:
            password = read_password(password_file(folder, bridge_identity(robot.name)))
            bridge = bridge_config(bridge_base, robot, password)
            target = bridge_file(folder, robot)
            target.parent.mkdir(mode=0o700, parents=True, exist_ok=True)
            _write(target, json.dumps(bridge, indent=2) + "\n")
    return path


def _edge_zid(folder: Path) -> str:
    """Return the edge router's Zenoh ID kept in ``folder``, made (random) the first time."""
    path = folder / EDGE_ZID
    zid = path.read_text().strip() if path.is_file() else ""
    if not zid:
        zid = secrets.token_hex(16)
        _write(path, zid + "\n")
    return zid


# ---------------------------------------------------------------- the README's table

_COLUMNS = (
    ("put / token", (Verb.PUT, Verb.TOKEN)),
    ("subscribe / watch", (Verb.SUBSCRIBE, Verb.WATCH)),
    ("query", (Verb.QUERY,)),
    ("answer", (Verb.ANSWER,)),
)


def permission_table(robots: Sequence[RobotConfig], *, simulator: bool = True) -> str:
    """Return the permission table as Markdown: one row per key, who may do what on it."""
    cells: dict[str, dict[str, list[str]]] = {}
    for grant in grants(robots, simulator=simulator):
        for key in grant.keys:
            row = cells.setdefault(key, {title: [] for title, _ in _COLUMNS})
            for title, verbs in _COLUMNS:
                if grant.verb in verbs and grant.identity not in row[title]:
                    row[title].append(grant.identity)
    order = sorted(cells, key=lambda key: _section(key))
    header = "| key | " + " | ".join(title for title, _ in _COLUMNS) + " |"
    lines = [header, "|" + " --- |" * (len(_COLUMNS) + 1)]
    for key in order:
        row = cells[key]
        who = (", ".join(row[title]) for title, _ in _COLUMNS)
        lines.append(f"| `{key}` | " + " | ".join(who) + " |")
    return "\n".join(lines) + "\n"


def _section(key: str) -> int:
    """Order the table: public API, internal keys, liveliness, simulator, robot side."""
    if not key.startswith(keys.ROOT + "/"):
        return 4
    rest = key.removeprefix(keys.ROOT + "/")
    if rest.startswith("alive/"):
        return 2
    if rest.startswith("sim/"):
        return 3
    return 0 if "/requests" in rest or rest.endswith("/status") else 1


# ---------------------------------------------------------------- command line


class EdgeSettings(BaseSettings):
    """The robot list of an edge box, as compose reads it (``.env``; the shell's env wins)."""

    model_config = SettingsConfigDict(env_prefix="LANGNAV_EDGE_", extra="ignore")

    robots: list[RobotConfig] = Field(default_factory=default_robots)


def _robots(text: str | None, env_file: Path | None) -> list[RobotConfig]:
    if text is not None:
        return EdgeSettings.model_validate({"robots": json.loads(text)}).robots
    return EdgeSettings(_env_file=env_file).robots


_MESHED = TypeAdapter(list[MeshedRouter])


def main(argv: Sequence[str] | None = None) -> None:
    """Write a deployment's credentials and router configuration, or print the table."""
    parser = argparse.ArgumentParser(prog="python -m tooling.access", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    gen = sub.add_parser("generate", help="write router.json5, users.txt and the passwords")
    gen.add_argument("--out", type=Path, required=True, help="the credentials folder")
    robots = gen.add_mutually_exclusive_group()
    robots.add_argument("--robots", help="JSON list of RobotConfig (default: LANGNAV_EDGE_ROBOTS)")
    robots.add_argument("--env-file", type=Path, help="read LANGNAV_EDGE_ROBOTS from this file")
    gen.add_argument("--simulator", action="store_true", help="add the sim_robot and tools users")
    gen.add_argument("--listen", action="append", help="router endpoint (repeatable)")
    gen.add_argument("--dictionary", help="users.txt's path as the router sees it")
    gen.add_argument(
        "--bridge-config", type=Path, help="write each robot's bridge-<namespace>.json5 from this"
    )
    gen.add_argument(
        "--meshed",
        help="JSON list of routers meshed with this one, each {name, identities, connect, "
        "listen, dictionary_file}: writes router-<name>.json5 and users-<name>.txt",
    )
    table = sub.add_parser("table", help="print the README's permission table")
    table.add_argument("--robots", help="JSON list of RobotConfig (default: bot1)")
    args = parser.parse_args(argv)
    try:
        if args.command == "table":
            print(permission_table(_robots(args.robots, None)), end="")  # noqa: T201 - CLI output
            return
        if args.env_file is not None and not args.env_file.is_file():
            parser.error(f"no such env file: {args.env_file}")
        robot_list = _robots(args.robots, args.env_file)
        simulator = bool(args.simulator)
        meshed = _MESHED.validate_json(args.meshed) if args.meshed else []
        path = write_deployment(
            args.out,
            robot_list,
            simulator=simulator,
            listen=args.listen or ["tcp/0.0.0.0:7447"],
            dictionary_file=args.dictionary,
            bridge_base=args.bridge_config,
            meshed=meshed,
        )
    except (
        ValueError,
        zenoh.ZError,
    ) as exc:  # bad JSON or robot list (pydantic's errors are ValueErrors)
        parser.error(str(exc))
    names = "\n".join(f"  {name}" for name in identities(robot_list, simulator=simulator))
    print(f"wrote {path} and the passwords of:\n{names}")  # noqa: T201 - CLI output
    for router in meshed:
        print(f"wrote {meshed_file(args.out, router.name)}")  # noqa: T201 - CLI output


if __name__ == "__main__":
    main()
