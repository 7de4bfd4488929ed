"""Follow every robot's request events over Zenoh, from a process of your own.

An app that is not langnav joins the router as the Zenoh user ``client`` (the router lets no
one in without a user and password, and ``client`` may subscribe to request events; see
docs/security.md). ``make run`` logs where the run's ``client`` password file is; on an edge
box it is ``deploy/zenoh/secrets/client.password``::

    LANGNAV_ZENOH_PASSWORD_FILE=/tmp/langnav-zenoh-…/client.password \\
        .venv/bin/python examples/follow_events.py            # or --json

It prints one line per event of every request of every robot (``--json``: the event as
published, a ``RequestEvent`` of ``shared/shared/messages/requests.py``) until Ctrl-C. Only
``eclipse-zenoh`` and the standard library are needed: copy it into your app.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import threading
from pathlib import Path
from typing import Any

import zenoh

EVENTS_KEY = "langnav/v1/robots/*/requests/*/events"
"""Every request's events, of every robot (``shared.keys.request_events("*")``)."""


def session_config(connect: list[str], user: str, password: str) -> zenoh.Config:
    """Return a client session's configuration: the router's endpoints and our credentials."""
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps(connect))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("transport/auth/usrpwd/user", json.dumps(user))
    conf.insert_json5("transport/auth/usrpwd/password", json.dumps(password))
    return conf


def event_line(event: dict[str, Any]) -> str:
    """Return one event as a line: robot, request, seq, stage and message."""
    return (
        f"{event['robot']} {event['request_id']} #{event['seq']} "
        f"{event['stage']}: {event['message']}"
    )


def main() -> None:
    """Print every request event until Ctrl-C."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    parser.add_argument("--json", action="store_true", help="print each event as published")
    args = parser.parse_args()
    connect = json.loads(os.environ.get("LANGNAV_ZENOH_CONNECT", '["tcp/127.0.0.1:7447"]'))
    user = os.environ.get("LANGNAV_ZENOH_USER", "client")
    password_file = os.environ.get("LANGNAV_ZENOH_PASSWORD_FILE")
    if not password_file:
        sys.exit("set LANGNAV_ZENOH_PASSWORD_FILE to the client's password file")
    password = Path(password_file).read_text().strip()

    def on_sample(sample: zenoh.Sample) -> None:
        try:
            event = json.loads(sample.payload.to_bytes())
            line = json.dumps(event) if args.json else event_line(event)
        except (ValueError, KeyError, TypeError):
            line = f"(not an event on {sample.key_expr})"
        print(line, flush=True)  # noqa: T201 - the example's output

    stop = threading.Event()
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    try:
        session = zenoh.open(session_config(connect, user, password))
    except zenoh.ZError as exc:
        sys.exit(f"cannot join the router at {', '.join(connect)} as {user}: {exc}")
    with session:
        session.declare_subscriber(EVENTS_KEY, on_sample)
        print(f"following {EVENTS_KEY} at {', '.join(connect)} as {user}", flush=True)  # noqa: T201
        # Woken now and then: a signal may land on one of Zenoh's threads.
        while not stop.wait(timeout=0.25):
            pass


if __name__ == "__main__":
    main()
