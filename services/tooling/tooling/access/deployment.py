"""A deployment's folder: the credentials, the routers' and the bridges' configurations.

:func:`write_deployment` (``python -m tooling.access generate``) writes ``router.json5``,
``users.txt`` (the router's ``user:password`` dictionary), one ``<identity>.password`` per
identity (made once, kept on later runs), each meshed router's configuration and dictionary
and, given the bridge's configuration, each robot's ``bridge-<namespace>.json5`` with its
credentials.
"""

from __future__ import annotations

import json
import os
import secrets
from collections.abc import Collection, Iterable, Sequence
from pathlib import Path
from typing import Any

import zenoh

from shared import keys
from shared.settings import RobotConfig, read_password
from tooling.access.policy import bridge_identity, grants, identities
from tooling.access.routers import (
    EDGE_ROUTER,
    MeshedRouter,
    meshed_grants,
    router_config,
    router_identity,
)

ROUTER_CONFIG = "router.json5"
DICTIONARY = "users.txt"


EDGE_ZID = "router.zid"
"""The edge box's router's Zenoh ID, in the credentials folder: made once, kept."""


def password_file(folder: Path, identity: str) -> Path:
    """Return where ``identity``'s password is kept in a credentials folder."""
    return folder / f"{keys.chunk(identity)}.password"


def meshed_file(folder: Path, name: str) -> Path:
    """Return where a meshed router's configuration is written."""
    return folder / f"{router_identity(name)}.json5"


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
        # Zenoh refuses an id with a leading 0 ("Leading 0s are not valid"): 1 in 16 did.
        zid = secrets.token_hex(16).lstrip("0") or "1"
        _write(path, zid + "\n")
    return zid
