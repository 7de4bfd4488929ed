"""Health probe of a langnav process, for container healthchecks.

``python -m shared.health vlm`` exits 0 when a liveliness token of a ``vlm`` instance running on
this host is visible through the router (the service's session is up, connected, and has
finished starting: services declare their token last), and 1 with the reason on stderr
otherwise. Instances are named ``<host>-<pid>`` by default (``settings.default_instance``), so the
probe of one container does not mistake another replica's token for its own. ``--instance``
matches other names (``*``: any instance); ``--url`` adds HTTP endpoints that must answer 2xx
(the gateway's ``/health``, the simulated VLM server's), and works without a service name.
The router and the identity come from ``LANGNAV_ZENOH_CONNECT``, ``LANGNAV_ZENOH_USER`` and
``LANGNAV_ZENOH_PASSWORD_FILE``, as for the service itself: in its container the probe joins as
the service, whose grants include watching the liveliness tokens.
"""

from __future__ import annotations

import argparse
import urllib.error
import urllib.request
from collections.abc import Sequence

import zenoh

from shared import keys
from shared.bus import Bus
from shared.settings import ZenohSettings, default_instance
from shared.zenoh_bus import ZenohBus, open_session


def host_instance_prefix() -> str:
    """Return the part of this host's default instance names before the pid (``<host>-``)."""
    host, _pid = default_instance().rsplit("-", 1)
    return f"{host}-"


def token_key(service: str, instance: str | None) -> str:
    """Return the liveliness key to look for: ``instance`` if given, else this host's instances."""
    if instance is None:
        return keys.alive_prefixed(service, host_instance_prefix())
    return keys.alive(service, instance)


def check_alive(bus: Bus, key: str, *, timeout: float) -> str | None:
    """Return why no token matches ``key``, or None when one is alive."""
    if bus.alive(key, timeout=timeout):
        return None
    return f"no liveliness token {key} within {timeout:g} s"


def check_url(url: str, *, timeout: float) -> str | None:
    """Return why ``url`` does not answer 2xx, or None when it does."""
    try:
        with urllib.request.urlopen(url, timeout=timeout) as resp:  # noqa: S310 - our own URL
            status = int(resp.status)
    except urllib.error.HTTPError as exc:
        status = exc.code
    except (urllib.error.URLError, OSError) as exc:
        return f"{url}: {exc}"
    return None if 200 <= status < 300 else f"{url}: HTTP {status}"


def probe(
    service: str | None,
    *,
    instance: str | None = None,
    urls: Sequence[str] = (),
    zenoh_settings: ZenohSettings | None = None,
    timeout: float = 3.0,
) -> list[str]:
    """Run every check; return the problems found (empty: healthy)."""
    problems = [p for url in urls if (p := check_url(url, timeout=timeout)) is not None]
    if service is None:
        return problems
    key = token_key(service, instance)
    settings = zenoh_settings if zenoh_settings is not None else ZenohSettings()
    try:
        session = open_session(settings)
    except zenoh.ZError as exc:
        return [*problems, f"cannot reach the router {settings.connect}: {exc}"]
    with session:
        bus = ZenohBus(session, workers=1)
        try:
            problem = check_alive(bus, key, timeout=timeout)
        finally:
            bus.close()
    return problems if problem is None else [*problems, problem]


def build_parser() -> argparse.ArgumentParser:
    """Return the command line parser of the probe."""
    parser = argparse.ArgumentParser(prog="python -m shared.health", description=__doc__)
    parser.add_argument("service", nargs="?", help="service whose liveliness token must be alive")
    parser.add_argument(
        "--instance", help="token instance name, or * for any (default: instances of this host)"
    )
    parser.add_argument(
        "--url", action="append", default=[], help="HTTP URL that must answer 2xx (repeatable)"
    )
    parser.add_argument("--timeout", type=float, default=3.0, help="seconds per check")
    return parser


def main(argv: Sequence[str] | None = None) -> None:
    """Exit 0 when healthy, else exit 1 naming each problem."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.service is None and not args.url:
        parser.error("give a service, a --url, or both")
    if args.service is None and args.instance is not None:
        parser.error("--instance needs a service")
    if args.timeout <= 0:
        parser.error("--timeout must be positive")
    try:
        problems = probe(args.service, instance=args.instance, urls=args.url, timeout=args.timeout)
    except ValueError as exc:  # a service or instance that is not a valid key chunk
        parser.error(str(exc))
    if problems:
        raise SystemExit("unhealthy: " + "; ".join(problems))


if __name__ == "__main__":
    zenoh.init_log_from_env_or("error")
    main()
