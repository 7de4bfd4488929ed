"""shared.access: the grants, the routers' configuration built from them, the README's table.

The routers enforcing it are tested in tests/integration/test_access_control.py.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import zenoh

from shared import access, keys
from shared.settings import RobotConfig, default_robots

README = Path(__file__).resolve().parents[2] / "README.md"
ROBOTS = [
    RobotConfig(name="bot1"),
    RobotConfig(name="tb3", namespace="lab/tb3", color_compressed=True),
]


def _who(verb: access.Verb, key: str, *, simulator: bool = True) -> set[str]:
    return {
        g.identity
        for g in access.grants(ROBOTS, simulator=simulator)
        if g.verb is verb and key in g.keys
    }


def test_the_readme_shows_the_table_the_routers_enforce() -> None:
    assert access.permission_table(default_robots()) in README.read_text()


def test_every_granted_key_is_a_canonical_key_expression() -> None:
    for grant in access.grants(ROBOTS, simulator=True):
        for key in grant.keys:
            assert str(zenoh.KeyExpr(key)) == key, (grant, key)


@pytest.mark.parametrize("robot", ROBOTS, ids=lambda r: r.name)
def test_only_the_navigator_drives_and_only_the_robot_side_serves_it(robot: RobotConfig) -> None:
    action = access.robot_keys(robot).action
    side = {access.bridge_identity(robot.name), access.SIMULATOR}
    for key in (action.send_goal, action.get_result):
        assert _who(access.Verb.QUERY, key) == {access.NAVIGATOR}, key
    assert _who(access.Verb.QUERY, action.cancel_goal) == {access.NAVIGATOR, access.COORDINATOR}
    for key in (action.send_goal, action.get_result, action.cancel_goal):
        assert _who(access.Verb.ANSWER, key) == side, key
    assert _who(access.Verb.QUERY, keys.navigate(keys.ANY)) == {access.COORDINATOR}
    assert _who(access.Verb.ANSWER, keys.navigate(keys.ANY)) == {access.NAVIGATOR}


def test_the_simulator_and_the_tools_exist_only_on_a_simulator() -> None:
    robot_box = access.identities(ROBOTS, simulator=False)
    assert access.SIMULATOR not in robot_box and access.TOOLS not in robot_box
    assert set(access.identities(ROBOTS, simulator=True)) - set(robot_box) == {
        access.SIMULATOR,
        access.TOOLS,
    }


def test_a_compressed_colour_is_read_where_the_robot_publishes_it() -> None:
    tb3 = ROBOTS[1]
    key = keys.ros_key(tb3.bridge_namespace, tb3.color_topic)
    assert key == "lab/tb3/camera/color/image_raw/compressed"
    assert _who(access.Verb.SUBSCRIBE, key) == {access.COORDINATOR}
    assert _who(access.Verb.PUT, key) == {"bridge-tb3", access.SIMULATOR}


def test_the_router_configuration_is_valid_zenoh(tmp_path: Path) -> None:
    bridge = README.parent / "deploy" / "bridge" / "bridge.json5"
    path = access.write_deployment(
        tmp_path, ROBOTS, simulator=True, listen=["tcp/127.0.0.1:7447"], bridge_base=bridge
    )
    assert path == tmp_path / access.ROUTER_CONFIG
    assert (tmp_path / "bridge-bot1.json5").is_file()
    conf = zenoh.Config.from_file(str(path))
    acl = json.loads(conf.get_json("access_control"))
    assert acl["enabled"] and acl["default_permission"] == "deny"
    rules = {r["id"] for r in acl["rules"]}
    for policy in acl["policies"]:
        assert set(policy["rules"]) <= rules and policy["subjects"] == [policy["id"]]
    users = dict(line.split(":", 1) for line in (tmp_path / "users.txt").read_text().split())
    assert sorted(users) == sorted(access.identities(ROBOTS, simulator=True))
    assert len(set(users.values())) == len(users)  # one password each


def test_a_namespace_that_is_no_file_name_is_refused(tmp_path: Path) -> None:
    assert access.bridge_file(tmp_path, ROBOTS[1]) == tmp_path / "bridge-lab/tb3.json5"
    for namespace in ("../etc", "a b", "/"):
        with pytest.raises(ValueError, match="no file name"):
            access.bridge_file(tmp_path, RobotConfig(name="r", namespace=namespace))


@pytest.mark.parametrize(
    "args",
    [
        ["generate", "--robots", "not json"],
        ["generate", "--robots", '[{"name": "bad name"}]'],
        ["generate", "--env-file", "/nonexistent/.env"],
    ],
)
def test_bad_command_lines_are_usage_errors(tmp_path: Path, args: list[str]) -> None:
    with pytest.raises(SystemExit) as exited:
        access.main([args[0], "--out", str(tmp_path / "out"), *args[1:]])
    assert exited.value.code == 2


def test_the_robots_come_from_the_env_file_as_compose_reads_them(tmp_path: Path) -> None:
    env = tmp_path / ".env"
    env.write_text('LANGNAV_EDGE_ROBOTS=[{"name": "bot7"}]\nLANGNAV_GATEWAY_API_KEY=x\n')
    access.main(["generate", "--out", str(tmp_path / "out"), "--env-file", str(env)])
    users = (tmp_path / "out" / "users.txt").read_text()
    assert "bridge-bot7:" in users and "bridge-bot1:" not in users
