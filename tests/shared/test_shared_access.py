"""tooling.access: the grants, the routers' configuration built from them, the README's table.

The routers enforcing it are tested in tests/integration/test_access_control.py.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import zenoh

from shared import keys
from shared.settings import RobotConfig, default_robots
from tooling import access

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
    action = keys.robot_keys(robot).action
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
    # The coordinator for requests, the gateway for the chat page's camera view.
    assert _who(access.Verb.SUBSCRIBE, key) == {access.COORDINATOR, access.GATEWAY}
    assert _who(access.Verb.PUT, key) == {"bridge-tb3", access.SIMULATOR}
    raw = keys.ros_key(tb3.bridge_namespace, tb3.topics.color_image)
    assert _who(access.Verb.SUBSCRIBE, raw) == {access.COORDINATOR}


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
        ["generate", "--meshed", '[{"name": "gpu", "identities": ["vlm"]}]'],  # no connect
        ["generate", "--meshed", '[{"name": "gpu", "identities": ["nobody"], "connect": ["x"]}]'],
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


def _meshed(name: str, *identities: str) -> access.MeshedRouter:
    return access.MeshedRouter(
        name=name, identities=identities, listen=("tcp/127.0.0.1:7448",), connect=("tcp/e:7447",)
    )


def _users(path: Path) -> dict[str, str]:
    return dict(line.split(":", 1) for line in path.read_text().split())


def test_a_meshed_router_serves_its_side_and_logs_in_to_the_edge(tmp_path: Path) -> None:
    behind = ("bridge-bot1", access.VLM)
    edge_path = access.write_deployment(
        tmp_path,
        ROBOTS,
        simulator=False,
        listen=["tcp/0.0.0.0:7447"],
        meshed=[_meshed("r1", *behind)],
    )
    edge = zenoh.Config.from_file(str(edge_path))
    robot = zenoh.Config.from_file(str(access.meshed_file(tmp_path, "r1")))
    zid = (tmp_path / access.EDGE_ZID).read_text().strip()
    assert json.loads(edge.get_json("id")) == zid
    # Each router's dictionary holds its own side only; the robot's router is a user of the edge.
    edge_users = _users(tmp_path / "users.txt")
    assert set(edge_users) == {
        *(set(access.identities(ROBOTS, simulator=False)) - set(behind)),
        "router-r1",
    }
    assert set(_users(tmp_path / "users-r1.txt")) == set(behind)
    assert json.loads(robot.get_json("connect/endpoints")) == ["tcp/e:7447"]
    usrpwd = json.loads(robot.get_json("transport/auth/usrpwd"))
    assert (usrpwd["user"], usrpwd["password"]) == ("router-r1", edge_users["router-r1"])
    assert usrpwd["dictionary_file"] == str((tmp_path / "users-r1.txt").resolve())
    # Deny by default on both; the robot's router knows the edge's by its Zenoh ID.
    for conf in (edge, robot):
        acl = json.loads(conf.get_json("access_control"))
        assert acl["enabled"] and acl["default_permission"] == "deny"
    subjects = json.loads(robot.get_json("access_control"))["subjects"]
    [edge_router] = [s for s in subjects if s["id"] == access.EDGE_ROUTER]
    assert edge_router["zids"] == [zid] and edge_router["usernames"] is None
    # The ID and the passwords are kept when the folder is written again.
    access.write_deployment(
        tmp_path,
        ROBOTS,
        simulator=False,
        listen=["tcp/0.0.0.0:7447"],
        meshed=[_meshed("r1", *behind)],
    )
    assert (tmp_path / access.EDGE_ZID).read_text().strip() == zid
    assert _users(tmp_path / "users.txt") == edge_users


def test_a_peer_router_gets_exactly_the_grants_of_who_is_behind_it() -> None:
    everyone = access.grants(ROBOTS, simulator=True)
    behind = {"bridge-bot1", access.VLM}
    here = access.meshed_grants(everyone, {access.COORDINATOR}, {"router-r1": behind})

    def granted(identities: set[str], grants: list[access.Grant]) -> set[tuple[str, str]]:
        return {(g.verb, k) for g in grants if g.identity in identities for k in g.keys}

    assert granted({"router-r1"}, here) == granted(behind, everyone)
    assert granted({access.COORDINATOR}, here) == granted({access.COORDINATOR}, everyone)
    assert {g.identity for g in here} == {access.COORDINATOR, "router-r1"}
    # Not a navigator's grant: the robot's router cannot send a goal on the edge box.
    assert (access.Verb.QUERY, keys.robot_keys(ROBOTS[0]).action.send_goal) not in granted(
        {"router-r1"}, here
    )


@pytest.mark.parametrize(
    "meshed, error",
    [
        ([("r1", "nobody")], "no identity 'nobody'"),
        ([("r1", access.VLM), ("r2", access.VLM)], "behind two routers"),
        ([("r1", access.VLM), ("r1", "bridge-bot1")], "same name"),
    ],
)
def test_a_bad_mesh_is_refused(tmp_path: Path, meshed: list[tuple[str, ...]], error: str) -> None:
    routers = [_meshed(name, *identities) for name, *identities in meshed]
    with pytest.raises(ValueError, match=error):
        access.write_deployment(
            tmp_path, ROBOTS, simulator=True, listen=["tcp/e:1"], meshed=routers
        )
