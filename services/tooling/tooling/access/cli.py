"""The command line, python -m tooling.access: write a deployment's credentials and router
configuration (generate), or print the README's permission table (table).
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from pathlib import Path

import zenoh
from pydantic import Field, TypeAdapter
from pydantic_settings import BaseSettings, SettingsConfigDict

from shared import keys
from shared.settings import RobotConfig, default_robots
from tooling.access.deployment import meshed_file, write_deployment
from tooling.access.policy import Verb, grants, identities
from tooling.access.routers import MeshedRouter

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
