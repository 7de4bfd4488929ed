"""The router and bridge configurations under deploy/, read by Zenoh's own JSON5 parser."""

from __future__ import annotations

import json
import re
import shutil
import stat
import tomllib
from pathlib import Path
from typing import Any

import pytest
import yaml
import zenoh

from navigator.config import NavigatorSettings
from shared.settings import RobotConfig, RobotTopics
from tooling import access

DEPLOY = Path(__file__).resolve().parents[2] / "deploy"

# realsense2_camera 4.x puts its node "camera" in namespace "camera".
REALSENSE_4 = RobotTopics(
    color_image="/camera/camera/color/image_raw",
    camera_info="/camera/camera/color/camera_info",
    depth_image="/camera/camera/aligned_depth_to_color/image_raw",
)


def _get(path: Path, key: str) -> Any:
    return json.loads(zenoh.Config.from_file(str(path)).get_json(key))


def _matches(patterns: list[str], name: str) -> bool:
    # The bridge's allow entries are regular expressions that must match the whole ROS name.
    return any(re.fullmatch(p, name) for p in patterns)


@pytest.fixture(scope="module")
def compose_secrets(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Return a folder written as `make zenoh-access PROFILE=sim` writes deploy/zenoh/secrets."""
    out = tmp_path_factory.mktemp("secrets")
    access.main(
        [
            "generate",
            "--out",
            str(out),
            "--env-file",
            str(DEPLOY.parent / ".env.example"),
            "--listen",
            "tcp/0.0.0.0:7447",
            "--dictionary",
            "/etc/zenoh/secrets/users.txt",
            "--bridge-config",
            str(DEPLOY / "bridge" / "bridge.json5"),
            "--simulator",
        ]
    )
    return out


def test_the_compose_router_listens_on_7447_with_access_control(compose_secrets: Path) -> None:
    router = compose_secrets / access.ROUTER_CONFIG
    assert _get(router, "mode") == "router"
    assert _get(router, "listen/endpoints") == ["tcp/0.0.0.0:7447"]
    assert _get(router, "scouting/multicast/enabled") is False
    # The folder is mounted at /etc/zenoh/secrets in the router's container (compose.yaml).
    assert _get(router, "transport/auth/usrpwd/dictionary_file") == "/etc/zenoh/secrets/users.txt"
    acl = _get(router, "access_control")
    assert acl["enabled"] is True and acl["default_permission"] == "deny"
    users = [line.split(":", 1)[0] for line in (compose_secrets / "users.txt").read_text().split()]
    assert sorted(users) == sorted(s["id"] for s in acl["subjects"])
    assert {access.SIMULATOR, access.TOOLS, "bridge-bot1"} <= set(users)


def test_the_folder_keeps_its_passwords_and_hides_them(
    compose_secrets: Path, tmp_path: Path
) -> None:
    folder = shutil.copytree(compose_secrets, tmp_path / "secrets")
    before = {p.name: p.read_text() for p in folder.glob("*.password")}
    access.main(["generate", "--out", str(folder), "--robots", '[{"name": "bot1"}]'])
    after = {p.name: p.read_text() for p in folder.glob("*.password")}
    assert before == after and len(set(before.values())) == len(before)
    assert stat.S_IMODE(folder.stat().st_mode) == 0o700
    users = (folder / "users.txt").read_text()
    assert "sim_robot:" not in users  # no simulator asked for: its user is not let in
    assert access.password_file(folder, access.SIMULATOR).is_file()


def test_each_bridge_config_is_the_bridge_json5_with_its_robot_credentials(
    compose_secrets: Path,
) -> None:
    base = DEPLOY / "bridge" / "bridge.json5"
    bridge = compose_secrets / "bridge-bot1.json5"
    for key in ("mode", "scouting", "plugins", "connect/endpoints", "listen/endpoints"):
        assert _get(bridge, key) == _get(base, key), key
    assert _get(bridge, "transport/auth/usrpwd/user") == "bridge-bot1"
    password = (compose_secrets / "bridge-bot1.password").read_text().strip()
    assert _get(bridge, "transport/auth/usrpwd/password") == password


def test_bridge_routes_exactly_what_langnav_uses() -> None:
    bridge = DEPLOY / "bridge" / "bridge.json5"
    assert _get(bridge, "mode") == "client"
    allow = _get(bridge, "plugins/ros2dds")["allow"]
    assert set(allow) == {"publishers", "action_servers"}
    for topics in (RobotTopics(), REALSENSE_4):
        published = [topics.color_image, topics.camera_info, topics.depth_image]
        published += [topics.tf, topics.tf_static, topics.map, topics.plan]
        # The robot's JPEG colour, for a robot with color_compressed.
        published.append(RobotConfig(name="r", topics=topics, color_compressed=True).color_topic)
        for name in published:
            assert _matches(allow["publishers"], name), name
        assert _matches(allow["action_servers"], topics.navigate_to_pose)
        assert _matches(allow["action_servers"], topics.spin)
    for name in (
        "/cmd_vel",
        "/rosout",
        "/camera/color/image_raw/theora",
        "/camera/aligned_depth_to_color/image_raw/compressedDepth",
        "/parameter_events",
    ):
        assert not _matches(allow["publishers"], name), name


def test_bridge_action_timeouts_cover_the_navigator_waits() -> None:
    timeouts = _get(DEPLOY / "bridge" / "bridge.json5", "plugins/ros2dds")["queries_timeout"]
    actions = timeouts["actions"]
    navigator = NavigatorSettings()
    # The bridge must not give up on a query the navigator still waits for.
    assert actions["get_result"] > navigator.result_timeout_s
    assert actions["send_goal"] >= navigator.send_goal_timeout_s
    assert actions["cancel_goal"] >= navigator.cancel_timeout_s


def test_one_zenoh_version_everywhere() -> None:
    # The Python binding, the router image, the bridge image and our bridge build speak one Zenoh.
    repo = DEPLOY.parent
    lock = tomllib.loads((repo / "uv.lock").read_text())
    [python] = [p["version"] for p in lock["package"] if p["name"] == "eclipse-zenoh"]
    compose = yaml.safe_load((repo / "compose.yaml").read_text())["services"]
    # Upstream's images by default; `make images` may set local stand-ins of the same version.
    assert compose["router"]["image"] == f"${{LANGNAV_EDGE_ZENOH_IMAGE:-eclipse/zenoh:{python}}}"
    assert compose["bridge"]["image"] == (
        f"${{LANGNAV_EDGE_BRIDGE_IMAGE:-eclipse/zenoh-bridge-ros2dds:{python}}}"
    )
    bases = (DEPLOY / "images" / "bases.sh").read_text()
    for image in ("eclipse/zenoh", "langnav/zenoh", "eclipse/zenoh-bridge-ros2dds"):
        assert f"{image}:{python}" in bases, image
    cargo = tomllib.loads((DEPLOY / "bridge" / "Cargo.toml").read_text())["dependencies"]
    for crate in ("zenoh", "zenoh-plugin-ros2dds"):
        assert cargo[crate]["version"] == f"={python}", crate
    rest = tomllib.loads((DEPLOY / "zenoh-plugin-rest" / "Cargo.toml").read_text())
    for crate in ("zenoh", "zenoh-plugin-rest", "zenoh-plugin-trait"):
        assert rest["dependencies"][crate]["version"] == f"={python}", crate
