"""compose.yaml and .env.example, checked without a Docker engine.

The real Compose CLI (``make compose-cli`` builds it; ``make test`` passes it as
LANGNAV_COMPOSE_CLI) resolves the file for every profile; the checks then read what a container
would get: each built service maps to a workspace package with a ``__main__``, every LANGNAV_*
variable a Python container gets is a setting its Settings class reads (pydantic-settings names,
nested ``__`` fields, the shared LANGNAV_ZENOH_*), the Settings class builds from exactly that
environment (so every required setting is provided and every value parses), the defaults that
.env.example states are the real ones, its examples are valid, secrets have no default, and
every service has a healthcheck, a restart policy and waits for healthy dependencies.
"""

from __future__ import annotations

import importlib
import json
import os
import re
import subprocess
import tomllib
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
import yaml
from pydantic import AliasChoices, BaseModel, SecretStr
from pydantic.fields import FieldInfo
from pydantic_settings import BaseSettings

from navigator.config import NavigatorSettings
from shared.health import build_parser
from tooling.access import ROUTER_CONFIG
from tooling.wiring import IDENTITIES

REPO = Path(__file__).resolve().parents[2]
COMPOSE_FILE = REPO / "compose.yaml"
ENV_EXAMPLE = REPO / ".env.example"
PROFILES = ("sim", "robot", "robot-sim")
SECRETS = {"LANGNAV_GATEWAY_API_KEY": "gateway-key", "LANGNAV_VLM_API_KEY": "vlm-key"}
OPTIONAL_SECRETS = {"LANGNAV_GATEWAY_API_KEYS"}
"""Secret settings that may stay unset: more keys beside a required one (passed through)."""
NON_PYTHON = {"router", "bridge"}
NOT_DEPLOYED = {"evaluator", "cli", "tooling"}
"""Workspace packages that are tools, not services (the evaluation harness, the langnav command,
the launcher, router and access-control generator)."""

_ASSIGNMENT = re.compile(
    r"^(?P<mark>#\s*(?P<eg>e\.g\.\s+)?)?(?P<name>[A-Z][A-Z0-9_]*)=(?P<value>.*)$"
)


# ----------------------------------------------------------------------------------- helpers


@dataclass(frozen=True)
class EnvLine:
    """One assignment of .env.example."""

    name: str
    kind: str
    """``active`` (``NAME=value``), ``default`` (``# NAME=value``: states the default) or
    ``example`` (``# e.g. NAME=value``)."""
    text: str
    """The assignment as an env file line."""


def env_example_lines() -> list[EnvLine]:
    """Parse every assignment of .env.example, commented or not."""
    lines = []
    for raw in ENV_EXAMPLE.read_text().splitlines():
        m = _ASSIGNMENT.match(raw)
        if m is not None:
            kind = "active" if not m["mark"] else "example" if m["eg"] else "default"
            lines.append(EnvLine(m["name"], kind, f"{m['name']}={m['value']}"))
    return lines


def compose_cli() -> Path:
    """Return the Compose CLI built by ``make compose-cli`` (skip when none is given)."""
    value = os.environ.get("LANGNAV_COMPOSE_CLI")
    if not value:
        pytest.skip(
            "LANGNAV_COMPOSE_CLI is not set: `make test` builds the Compose CLI and sets it "
            "(or run `make compose-cli` and point LANGNAV_COMPOSE_CLI at the binary)"
        )
    path = Path(value)
    if not path.is_file():
        # `make test` builds it first (compose-check), so only other entry points get here.
        pytest.skip(f"LANGNAV_COMPOSE_CLI={value} is not built yet: run `make compose-cli`")
    return path


def run_compose(
    env_file: Path | None, env: Mapping[str, str], *args: str
) -> subprocess.CompletedProcess[str]:
    """Run the CLI on compose.yaml, every profile on, with only ``env`` and ``env_file``."""
    command = [str(compose_cli()), "--project-directory", str(REPO), "-f", str(COMPOSE_FILE)]
    command += ["--env-file", str(env_file) if env_file is not None else os.devnull]
    for profile in PROFILES:
        command += ["--profile", profile]
    base = {k: os.environ[k] for k in ("PATH", "HOME") if k in os.environ}
    return subprocess.run(
        [*command, *args], env={**base, **env}, capture_output=True, text=True, timeout=60
    )


def render(env_file: Path | None, env: Mapping[str, str] = SECRETS) -> dict[str, Any]:
    """Return compose.yaml as the CLI resolves it, as JSON."""
    done = run_compose(env_file, env, "config", "--format", "json")
    assert done.returncode == 0, done.stderr
    rendered: dict[str, Any] = json.loads(done.stdout)
    return rendered


def env_file(path: Path, lines: list[str]) -> Path:
    """Write an env file of ``NAME=value`` lines."""
    path.write_text("".join(f"{line}\n" for line in lines))
    return path


def python_services(rendered: Mapping[str, Any]) -> Iterator[tuple[str, str, dict[str, Any]]]:
    """Yield (compose service, package, definition) of every service built from deploy/."""
    for name, service in sorted(rendered["services"].items()):
        if "build" in service:
            yield name, service["build"]["args"]["SERVICE"], service


def settings_class(package: str) -> type[BaseSettings]:
    """Return the one Settings class defined in ``<package>.config``."""
    module = importlib.import_module(f"{package}.config")
    found = [
        v
        for v in vars(module).values()
        if isinstance(v, type) and issubclass(v, BaseSettings) and v.__module__ == module.__name__
    ]
    assert len(found) == 1, f"{package}.config defines {found}; expected one Settings class"
    return found[0]


def _made_by_default(factory: object, cls: type[BaseSettings]) -> bool:
    return factory is cls


def _aliases(field: FieldInfo) -> list[str]:
    # pydantic-settings reads an aliased field under its aliases as they are, without prefix.
    alias = field.validation_alias or field.alias
    if alias is None:
        return []
    choices = alias.choices if isinstance(alias, AliasChoices) else [alias]
    assert all(isinstance(c, str) for c in choices), f"alias paths are not supported: {alias}"
    return [str(c).upper() for c in choices]


def _field_names(model: type[BaseModel], prefix: str, delimiter: str | None) -> set[str]:
    names = set()
    for field_name, field in model.model_fields.items():
        own = _aliases(field) or [f"{prefix}{field_name}".upper()]
        names |= set(own)
        name = own[0]
        nested = field.annotation
        if not (isinstance(nested, type) and issubclass(nested, BaseModel)):
            continue
        if delimiter:
            names |= _field_names(nested, f"{name}{delimiter}", delimiter)
        # A nested Settings made by its default factory reads its own prefix:
        # `zenoh: ZenohSettings` reads LANGNAV_ZENOH_CONNECT and the others.
        if issubclass(nested, BaseSettings) and _made_by_default(field.default_factory, nested):
            names |= env_names(nested)
    return names


def env_names(cls: type[BaseSettings]) -> set[str]:
    """Return every environment variable name ``cls`` reads (upper case)."""
    config = cls.model_config
    assert not config.get("case_sensitive"), cls
    return _field_names(cls, config.get("env_prefix") or "", config.get("env_nested_delimiter"))


def build_settings(
    cls: type[BaseSettings], env: Mapping[str, str | None], monkeypatch: pytest.MonkeyPatch
) -> BaseSettings:
    """Construct ``cls`` from exactly ``env`` (this process's LANGNAV_* variables removed)."""
    with monkeypatch.context() as patch:
        for key in [k for k in os.environ if k.startswith("LANGNAV_")]:
            patch.delenv(key)
        for key, value in env.items():
            if value is not None:
                patch.setenv(key, value)
        return cls()


def compose_variables() -> set[str]:
    """Return every variable compose.yaml reads: ``${NAME...}`` and valueless environment keys."""
    text = "\n".join(
        line for line in COMPOSE_FILE.read_text().splitlines() if not line.lstrip().startswith("#")
    )
    names = set(re.findall(r"\$\{([A-Za-z_][A-Za-z0-9_]*)", text))
    for service in yaml.safe_load(text)["services"].values():
        names |= {k for k, v in service.get("environment", {}).items() if v is None}
    return names


# ------------------------------------------------------------------------------------ fixtures


@pytest.fixture(scope="module")
def example() -> dict[str, Any]:
    """compose.yaml rendered with .env.example as it is (the secrets given)."""
    return render(ENV_EXAMPLE)


@pytest.fixture(scope="module")
def defaults(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """compose.yaml rendered with every default that .env.example states set explicitly."""
    lines = [line.text for line in env_example_lines() if line.kind != "example"]
    return render(env_file(tmp_path_factory.mktemp("env") / "defaults.env", lines))


# --------------------------------------------------------------------------------------- tests


@pytest.mark.parametrize("profiles", [(), *((p,) for p in PROFILES), PROFILES])
def test_the_compose_cli_accepts_the_file(profiles: tuple[str, ...]) -> None:
    command = [str(compose_cli()), "-f", str(COMPOSE_FILE), "--env-file", str(ENV_EXAMPLE)]
    for profile in profiles:
        command += ["--profile", profile]
    base = {k: os.environ[k] for k in ("PATH", "HOME") if k in os.environ}
    done = subprocess.run(
        [*command, "config", "--quiet"],
        env={**base, **SECRETS},
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 0, done.stderr


@pytest.mark.parametrize("secret", sorted(SECRETS))
@pytest.mark.parametrize("value", [None, ""])
def test_secrets_have_no_default(secret: str, value: str | None) -> None:
    env = {k: v for k, v in SECRETS.items() if k != secret}
    if value is not None:
        env[secret] = value
    done = run_compose(ENV_EXAMPLE, env, "config", "--quiet")
    assert done.returncode != 0
    assert secret in done.stderr


def test_every_secret_setting_is_a_required_variable() -> None:
    # Any SecretStr setting of a Python service must be in SECRETS (required, no default).
    text = COMPOSE_FILE.read_text()
    for package in _packages():
        cls = settings_class(package)
        prefix = (cls.model_config.get("env_prefix") or "").upper()
        for field_name, field in cls.model_fields.items():
            if SecretStr in getattr(field.annotation, "__args__", (field.annotation,)):
                name = f"{prefix}{field_name}".upper()
                if name in OPTIONAL_SECRETS:
                    continue
                assert name in SECRETS, f"{name} is a secret: make it required in compose.yaml"
                assert re.search(rf"\$\{{{name}:\?", text), f"{name} must use ${{{name}:?...}}"


def _packages() -> list[str]:
    """Return the service packages of the workspace (every services/* but the tools)."""
    found = {p.parent.name for p in (REPO / "services").glob("*/pyproject.toml")}
    assert NOT_DEPLOYED <= found, "a package in NOT_DEPLOYED is gone: update the list"
    return sorted(found - NOT_DEPLOYED)


def test_every_service_package_is_deployed(example: dict[str, Any]) -> None:
    # Profile robot-sim runs the sim_robot package once more, in dds mode.
    assert sorted({package for _, package, _ in python_services(example)}) == _packages()


def test_no_image_installs_the_tooling() -> None:
    # deploy/Dockerfile syncs langnav-shared and the service's package as uv.lock locks them:
    # what they depend on, and nothing of the tooling, goes into an image.
    lock = tomllib.loads((REPO / "uv.lock").read_text())
    requires = {p["name"]: [d["name"] for d in p.get("dependencies", [])] for p in lock["package"]}
    for package in _packages():
        seen: set[str] = set()
        todo = ["langnav-" + package.replace("_", "-")]
        while todo:
            name = todo.pop()
            if name not in seen:
                seen.add(name)
                todo += requires[name]
        assert "langnav-tooling" not in seen, package


def test_every_build_target_and_command_exist(example: dict[str, Any]) -> None:
    for name, package, service in python_services(example):
        build = service["build"]
        dockerfile = Path(build["context"]) / build["dockerfile"]
        assert dockerfile.is_file(), (name, dockerfile)
        stages = re.findall(r"^FROM\s+\S+\s+AS\s+(\S+)", dockerfile.read_text(), re.M | re.I)
        assert build["target"] in stages, (name, build["target"], stages)
        project = tomllib.loads((REPO / "services" / package / "pyproject.toml").read_text())
        dist = "langnav-" + package.replace("_", "-")
        assert project["project"]["name"] == dist, name
        # The image runs the `langnav-<package>` console script (deploy/Dockerfile).
        assert project["project"]["scripts"][dist] == f"{package}.__main__:main", name
        main = importlib.import_module(f"{package}.__main__")
        assert callable(main.main), name


def test_every_service_has_a_healthcheck_and_a_restart_policy(example: dict[str, Any]) -> None:
    for name, service in example["services"].items():
        test = service.get("healthcheck", {}).get("test")
        assert test and test[0] in ("CMD", "CMD-SHELL"), (name, test)
        assert not service["healthcheck"].get("disable"), name
        assert service.get("restart") in ("unless-stopped", "always", "on-failure"), name


def test_services_wait_for_healthy_dependencies(example: dict[str, Any]) -> None:
    for name, service in example["services"].items():
        depends = service.get("depends_on", {})
        if name != "router":
            assert "router" in depends, f"{name} must wait for the router"
        for dependency, spec in depends.items():
            assert spec["condition"] == "service_healthy", (name, dependency)
            assert dependency in example["services"], (name, dependency)


def test_python_healthchecks_probe_their_own_service(example: dict[str, Any]) -> None:
    for name, package, service in python_services(example):
        test = service["healthcheck"]["test"]
        assert test[:4] == ["CMD", "python", "-m", "shared.health"], (name, test)
        args = build_parser().parse_args(test[4:])
        assert args.service in (None, package), (name, args.service)
        env = service["environment"]
        for url in args.url:
            port = re.fullmatch(r"http://127\.0\.0\.1:(\d+)/\S*", url)
            assert port is not None, (name, url)
            # The probe asks the port the service is told to serve on.
            assert port[1] in {v for k, v in env.items() if k.endswith("PORT")}, (name, url)
        assert args.service or args.url, name


def test_env_example_documents_exactly_what_compose_reads() -> None:
    documented = {line.name for line in env_example_lines()}
    assert documented == compose_variables()
    # Each variable is documented once, as its default or as an active line (plus examples).
    stated = [line.name for line in env_example_lines() if line.kind != "example"]
    assert len(stated) == len(set(stated)), sorted(n for n in stated if stated.count(n) > 1)


def _check_environment(rendered: dict[str, Any], monkeypatch: pytest.MonkeyPatch) -> None:
    for name, package, service in python_services(rendered):
        cls = settings_class(package)
        env = service.get("environment", {})
        unknown = sorted(set(env) - env_names(cls))
        assert not unknown, f"{name}: {unknown} are not settings of {cls.__name__}"
        build_settings(cls, env, monkeypatch)  # every required setting given, every value valid


def test_container_environments_are_real_settings(
    example: dict[str, Any], defaults: dict[str, Any], monkeypatch: pytest.MonkeyPatch
) -> None:
    _check_environment(example, monkeypatch)
    _check_environment(defaults, monkeypatch)


@pytest.mark.parametrize(
    "line",
    [line for line in env_example_lines() if line.kind == "example"],
    ids=lambda line: line.name,
)
def test_env_example_examples_are_valid(
    line: EnvLine, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    _check_environment(render(env_file(tmp_path / "example.env", [line.text])), monkeypatch)


def test_stated_defaults_are_the_real_defaults(
    example: dict[str, Any], defaults: dict[str, Any], monkeypatch: pytest.MonkeyPatch
) -> None:
    for name in NON_PYTHON:
        assert example["services"][name] == defaults["services"][name], name
    for name, package, service in python_services(example):
        cls = settings_class(package)
        env = service["environment"]
        stated = defaults["services"][name]["environment"]
        for key, value in env.items():
            if value is not None:  # set by compose itself: the stated value must be the same
                assert stated[key] == value, (name, key)
        plain = build_settings(cls, env, monkeypatch)
        explicit = build_settings(cls, stated, monkeypatch)
        differing = {
            field for field in cls.model_fields if getattr(plain, field) != getattr(explicit, field)
        }
        assert not differing, f"{name}: .env.example states other defaults for {differing}"


def test_robots_and_bridge_agree(defaults: dict[str, Any], monkeypatch: pytest.MonkeyPatch) -> None:
    services = defaults["services"]
    robots = {}
    for name, package, service in python_services(defaults):
        cls = settings_class(package)
        if "robots" in cls.model_fields:
            # Every service that knows the robots gets the one list.
            key = f"{cls.model_config.get('env_prefix')}ROBOTS"
            assert key in service["environment"], f"{name} needs {key}"
            robots[package] = json.loads(service["environment"][key])
    assert len({json.dumps(r, sort_keys=True) for r in robots.values()}) == 1, robots
    navigator = build_settings(NavigatorSettings, services["navigator"]["environment"], monkeypatch)
    assert isinstance(navigator, NavigatorSettings)
    command = services["bridge"]["command"]
    namespace = command[command.index("--namespace") + 1]
    assert namespace.lstrip("/") in {r.bridge_namespace for r in navigator.robots}
    connect = command[command.index("--connect") + 1]
    published = services["router"]["ports"][0]
    assert connect == f"tcp/{published['host_ip']}:{published['published']}"
    assert published["target"] == 7447
    for name, _, service in python_services(defaults):
        # In the host's network (profile robot-sim's simulator) through the published port, as
        # the bridge; on compose's network by the router's name.
        host = service.get("network_mode") == "host"
        router = connect if host else "tcp/router:7447"
        assert json.loads(service["environment"]["LANGNAV_ZENOH_CONNECT"]) == [router], name
    # Profile robot-sim: the bridge finds the simulator's robot on its own DDS domain.
    sim = services["robot_sim"]["environment"]
    assert sim["LANGNAV_SIM_ROS_TRANSPORT"] == "dds"
    assert sim["LANGNAV_SIM_DDS_DOMAIN"] == services["bridge"]["environment"]["ROS_DOMAIN_ID"]
    assert services["robot_sim"]["network_mode"] == services["bridge"]["network_mode"] == "host"


def test_each_container_joins_the_bus_as_its_own_identity(example: dict[str, Any]) -> None:
    # tooling.wiring.IDENTITIES is how `make run` gives each process its identity: compose the same.
    folder = REPO / "deploy" / "zenoh" / "secrets"
    secrets = example["secrets"]
    for name, package, service in python_services(example):
        identity = IDENTITIES[package]
        env = service["environment"]
        assert env["LANGNAV_ZENOH_USER"] == identity, name
        assert env["LANGNAV_ZENOH_PASSWORD_FILE"] == "/run/secrets/zenoh_password", name
        [mount] = service["secrets"]
        assert mount["target"] == "zenoh_password", name
        assert Path(secrets[mount["source"]]["file"]) == folder / f"{identity}.password", name
    router = example["services"]["router"]
    assert router["command"][:2] == ["-c", f"/etc/zenoh/secrets/{ROUTER_CONFIG}"]
    assert [(v["source"], v["target"]) for v in router["volumes"]] == [
        (str(folder), "/etc/zenoh/secrets")
    ]
    bridge = example["services"]["bridge"]
    namespace = bridge["command"][bridge["command"].index("--namespace") + 1].lstrip("/")
    [volume] = bridge["volumes"]
    assert (volume["source"], volume["target"]) == (
        str(folder / f"bridge-{namespace}.json5"),
        "/etc/zenoh/bridge.json5",
    )
    assert volume["bind"]["create_host_path"] is False
