"""``langnav``: talk to robots through the gateway from a terminal or a script.

``say`` submits a request on the robot's chat websocket and follows it to its end (a progress
bar while it drives); Ctrl-C asks the robot to stop and waits for it to confirm. ``cancel``,
``robots`` and ``history`` use the REST API. ``--json`` prints one JSON object per line. The
exit status says how the request ended (:class:`cli.core.ExitStatus`); ``eval`` is the
evaluation harness (``evaluator.cli``).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import signal
import sys
import time
from collections.abc import Sequence
from typing import IO, Any

from pydantic import BaseModel, ValidationError

from cli.config import ClientSettings
from cli.core import (
    ExitStatus,
    Outcome,
    ProgressBar,
    event_line,
    labelled,
    outcome_of,
    unconfirmed,
)
from cli.gateway import ChatSocket, Gateway, GatewayError
from shared.errors import first_error
from shared.messages import CancelReply, Intent, RequestEvent, RequestStage

SUBMIT_REF = "langnav-cli"
CANCEL_REF = "langnav-cli-cancel"
RESUME_REF = "langnav-cli-resume"
RECONNECT_S = 30.0
"""How long ``say`` tries to get a lost websocket back (it resumes the request after)."""
RECONNECT_PAUSE_S = 1.0


def model_line(kind: str, model: BaseModel) -> str:
    """Return one ``--json`` line: the model's fields and ``"type": kind``."""
    return json.dumps({"type": kind, **model.model_dump(mode="json")})


class Printer:
    """Lines for people (a bar redrawn in place on a terminal) or JSON lines for scripts."""

    def __init__(self, json_mode: bool, out: IO[str] | None = None) -> None:
        self.json = json_mode
        self.out = out or sys.stdout
        self._tty = self.out.isatty()
        self._bar_open = False
        self._last_bar_step: int | None = None

    def line(self, text: str) -> None:
        """Print one line for people (nothing with ``--json``)."""
        if not self.json:
            self._close_bar()
            self.out.write(text + "\n")
            self.out.flush()

    def data(self, text: str) -> None:
        """Print one JSON line (nothing without ``--json``)."""
        if self.json:
            self.out.write(text + "\n")
            self.out.flush()

    def note(self, text: str) -> None:
        """Tell the person at the terminal, on stderr, whatever the output mode."""
        self._close_bar()
        sys.stderr.write(text + "\n")
        sys.stderr.flush()

    def bar(self, text: str, fraction_step: int) -> None:
        """Show a progress bar: redrawn on a terminal, else printed at each new step."""
        if self.json:
            return
        if self._tty:
            self.out.write("\r\x1b[K" + text)
            self.out.flush()
            self._bar_open = True
        elif fraction_step != self._last_bar_step:
            self.out.write(text + "\n")
            self.out.flush()
        self._last_bar_step = fraction_step

    def outcome(self, outcome: Outcome) -> None:
        """Print how the command ended."""
        listing = outcome.request_id is None and outcome.status is ExitStatus.SUCCEEDED
        self.line(outcome.message if listing else labelled(outcome.name, outcome.message))
        self.data(
            json.dumps(
                {
                    "type": "outcome",
                    "outcome": outcome.name,
                    "exit_status": int(outcome.status),
                    "request_id": outcome.request_id,
                    "message": outcome.message,
                }
            )
        )

    def _close_bar(self) -> None:
        if self._bar_open:
            self.out.write("\n")
            self._bar_open = False


class Follower:
    """Follow one request's frames on a chat socket to its end; ask for a stop on Ctrl-C."""

    def __init__(
        self,
        printer: Printer,
        robot: str,
        *,
        request_id: str | None = None,
        stopped: bool = False,
        show_events: bool = True,
    ) -> None:
        self.printer = printer
        self.show_events = show_events
        self.robot = robot
        self.request_id = request_id
        self.last_seq = -1
        self.interrupted = stopped
        """Whether we asked for the stop (Ctrl-C, or ``stopped``: asked already)."""
        self.cancel_sent = stopped
        self.socket: ChatSocket | None = None
        self._bar = ProgressBar()
        self._reply_shown = False

    async def ask_stop(self) -> None:
        """Ask for the request to be canceled, once it has an id and a socket."""
        self.interrupted = True
        if self.request_id is None or self.socket is None or self.cancel_sent:
            return
        self.cancel_sent = True
        cancel = {"type": "cancel", "request_id": self.request_id, "ref": CANCEL_REF}
        try:
            await self.socket.send(cancel)
        except GatewayError as exc:
            self.cancel_sent = False  # sent again once the socket is back
            self.printer.note(f"could not ask for the stop yet: {exc}")

    async def on_frame(self, frame: dict[str, Any]) -> Outcome | None:
        """Take one server frame; return the outcome once the request ended (or was refused)."""
        self.printer.data(json.dumps(frame))
        kind = frame["type"]
        try:
            if kind == "accepted" and frame.get("ref") == SUBMIT_REF:
                self.request_id = str(frame["request_id"])
                self.printer.line(labelled("request", f"{self.request_id} on {self.robot}"))
                if self.interrupted:
                    await self.ask_stop()
            elif kind == "reply" and frame.get("ref") == SUBMIT_REF:
                return await self._on_reply(frame)
            elif kind == "event":
                return self._on_event(RequestEvent.model_validate(frame["event"]))
            elif kind == "cancel_reply":
                reply = CancelReply.model_validate(frame["reply"])
                if not reply.accepted:
                    self.printer.note(f"cancel: {reply.message}")
            elif kind == "error":
                return self._on_error(frame)
        except (KeyError, ValidationError) as exc:
            raise GatewayError(ExitStatus.UNREACHABLE, f"a {kind} frame unlike any: {exc}") from exc
        return None

    async def _on_reply(self, frame: dict[str, Any]) -> Outcome | None:
        """A message that started no request ("where are you?", "stop", an answer)."""
        self.printer.line(labelled("reply", str(frame["text"])))
        acted_on = frame.get("request_id")
        if frame["intent"] != Intent.STOP.value or not acted_on:
            return Outcome(ExitStatus.SUCCEEDED, str(frame["text"]), acted_on)
        # A stop: say whether the robot confirmed it, as after Ctrl-C.
        self.request_id, self.interrupted, self.cancel_sent = str(acted_on), True, True
        self.show_events = False
        if self.socket is not None:
            await self.socket.send(_resume_frame(self.request_id, -1))
        return None

    def _on_event(self, event: RequestEvent) -> Outcome | None:
        if event.request_id != self.request_id or event.seq <= self.last_seq:
            return None  # another request's, or one we have (after a resume)
        self.last_seq = event.seq
        if event.stage.terminal:
            return outcome_of(event, interrupted=self.interrupted)
        if self.show_events:
            self._show(event)
        return None

    def _show(self, event: RequestEvent) -> None:
        progress = event.progress
        if event.stage is RequestStage.NAVIGATING and progress is not None:
            if self._bar.recovered(progress):
                self.printer.line(event_line(event))
            text = self._bar.update(progress)
            step = int(4 * (1 - progress.distance_remaining / max(self._bar.total_m, 1e-9)))
            self.printer.bar(labelled(event.stage.value, text), step)
        else:
            self.printer.line(event_line(event))
        if event.question is not None:
            options = "  ".join(f"[{o.index}] {o.label}" for o in event.question.options)
            self.printer.line(labelled("", f"{event.question.text}  {options}"))
            answer = f'langnav say "<your answer>" --robot {self.robot}'
            self.printer.line(labelled("", f"answer with: {answer}"))
        if event.reply and not self._reply_shown:
            self._reply_shown = True
            self.printer.line(labelled("", f"“{event.reply}”"))

    def _on_error(self, frame: dict[str, Any]) -> Outcome | None:
        message = str(frame["error"]["message"])
        ref = frame.get("ref")
        if ref == SUBMIT_REF or self.request_id is None:
            # The submission, or the socket itself (key, origin, robot) was refused.
            return Outcome(ExitStatus.REFUSED, message)
        if ref == CANCEL_REF:
            self.printer.note(f"the stop was not taken: {message}")
            return None
        if frame.get("request_id") == self.request_id:
            if self.interrupted:
                return unconfirmed(self.request_id, f"lost track of the request ({message})")
            return Outcome(ExitStatus.UNREACHABLE, f"lost track: {message}", self.request_id)
        self.printer.note(f"gateway: {message}")
        return None


async def follow(
    gateway: Gateway,
    follower: Follower,
    first: dict[str, Any],
    *,
    timeout: float,
    stop_wait: float,
) -> Outcome:
    """Send ``first`` on the chat socket and follow the request to its end.

    A lost socket is opened again (for up to ``RECONNECT_S``) and the request resumed after its
    last event. The first Ctrl-C asks for the stop and waits up to ``stop_wait`` for the robot
    to confirm it; a second one stops waiting.
    """
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout
    stop_by: list[float] = []
    timer: list[asyncio.Timeout] = []
    main = asyncio.current_task()
    interrupts = 0

    def ends() -> float:
        return min([deadline, *stop_by])

    def on_interrupt() -> None:
        nonlocal interrupts
        interrupts += 1
        if interrupts > 1 and main is not None:
            main.cancel()
            return
        follower.printer.note("stopping the robot… (Ctrl-C again to stop waiting)")
        stop_by.append(loop.time() + stop_wait)
        try:
            if timer:
                timer[0].reschedule(ends())
        except RuntimeError:
            pass  # between two receives: the next one waits until ends() already
        loop.create_task(follower.ask_stop())

    loop.add_signal_handler(signal.SIGINT, on_interrupt)
    lost_at: float | None = None
    try:
        while True:
            try:
                async with gateway.chat(follower.robot) as socket:
                    follower.socket = socket
                    await socket.send(first)
                    if follower.interrupted and not follower.cancel_sent:
                        await follower.ask_stop()
                    lost_at = None
                    while True:
                        async with asyncio.timeout_at(ends()) as t:
                            timer[:] = [t]
                            frame = await socket.receive()
                        outcome = await follower.on_frame(frame)
                        if outcome is not None:
                            return outcome
            except GatewayError as exc:
                follower.socket = None
                if exc.status is not ExitStatus.UNREACHABLE or follower.request_id is None:
                    raise
                lost_at = lost_at or loop.time()
                if loop.time() - lost_at > RECONNECT_S or loop.time() > ends():
                    raise
                follower.printer.note(f"{exc}; connecting again")
                await asyncio.sleep(RECONNECT_PAUSE_S)
                first = _resume_frame(follower.request_id, follower.last_seq)
    except TimeoutError:
        rid = follower.request_id
        if stop_by and loop.time() >= stop_by[0]:
            return unconfirmed(rid, f"no confirmation within {stop_wait:g} s")
        hint = f" (langnav cancel {rid} --robot {follower.robot})" if rid else ""
        return Outcome(
            ExitStatus.UNREACHABLE,
            f"no ending within {timeout:g} s; the request goes on{hint}",
            rid,
        )
    except asyncio.CancelledError:
        return unconfirmed(follower.request_id, "stopped waiting")
    except GatewayError as exc:
        if follower.interrupted and exc.status is ExitStatus.UNREACHABLE:
            return unconfirmed(follower.request_id, str(exc))
        return Outcome(exc.status, str(exc), follower.request_id)
    finally:
        loop.remove_signal_handler(signal.SIGINT)


async def say(gateway: Gateway, args: argparse.Namespace, printer: Printer) -> Outcome:
    """Submit ``args.text`` to the robot and follow it to its end."""
    submit = {
        "type": "submit",
        "text": args.text,
        "navigate": not args.no_navigate,
        "ref": SUBMIT_REF,
    }
    follower = Follower(printer, args.robot)
    return await follow(gateway, follower, submit, timeout=args.timeout, stop_wait=args.stop_wait)


async def cancel(gateway: Gateway, args: argparse.Namespace, printer: Printer) -> Outcome:
    """Cancel a request and wait (``--wait``) for the robot to confirm it stopped."""
    reply = await gateway.cancel(args.robot, args.request_id)
    printer.data(model_line("cancel_reply", reply))
    printer.line(reply.message)
    if args.wait <= 0:
        return unconfirmed(args.request_id, "not waiting for the confirmation")
    follower = Follower(
        printer, args.robot, request_id=args.request_id, stopped=True, show_events=False
    )
    resume = _resume_frame(args.request_id, -1)
    return await follow(gateway, follower, resume, timeout=args.wait, stop_wait=args.wait)


def _resume_frame(request_id: str, seq: int) -> dict[str, Any]:
    return {"type": "resume", "request_id": request_id, "seq": seq, "ref": RESUME_REF}


async def robots(gateway: Gateway, args: argparse.Namespace, printer: Printer) -> Outcome:
    """List the robots and what they do now."""
    statuses = await gateway.robots()
    for status in statuses:
        printer.data(model_line("robot", status))
        pose = status.pose
        where = f"({pose.x:.2f}, {pose.y:.2f}) {pose.yaw:+.2f} rad" if pose else "pose unknown"
        camera = "camera ok" if status.frames_ok else "NO CAMERA"
        busy = f"request {status.active_request}" if status.active_request else "idle"
        printer.line(f"{status.robot:<16} {camera:<9}  {where:<28} {busy}")
    return Outcome(ExitStatus.SUCCEEDED, f"{len(statuses)} robot(s)")


async def history(gateway: Gateway, args: argparse.Namespace, printer: Printer) -> Outcome:
    """List a robot's requests, newest first, a page at a time."""
    page = await gateway.history(args.robot, limit=args.limit, before=args.before)
    for record in page.records:
        printer.data(model_line("record", record))
        created = time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(record.created))
        printer.line(f"{created}  {record.request_id}  {record.stage.value:<10}  {record.text}")
    printer.data(json.dumps({"type": "page", "next_before": page.next_before}))
    more = ""
    if page.next_before is not None:
        more = f"; older: langnav history --robot {args.robot} --before {page.next_before!r}"
    return Outcome(ExitStatus.SUCCEEDED, f"{len(page.records)} request(s){more}")


COMMANDS = {"say": say, "cancel": cancel, "robots": robots, "history": history}


def parser() -> argparse.ArgumentParser:
    """Return the ``langnav`` argument parser."""
    top = argparse.ArgumentParser(
        prog="langnav",
        description="Talk to langnav robots through the gateway.",
        epilog="exit status: 0 succeeded, 1 failed, 2 usage, 3 canceled (the robot confirmed "
        "its stop), 4 stop unconfirmed (the robot may still be moving), 5 refused by the "
        "gateway, 6 gateway unreachable or no ending in time. `langnav eval --help`: the "
        "evaluation harness.",
    )
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--gateway", help="gateway URL (LANGNAV_GATEWAY_URL; default local)")
    common.add_argument("--api-key", help="API key (better: LANGNAV_GATEWAY_API_KEY)")
    common.add_argument("--json", action="store_true", help="one JSON object per line")
    sub = top.add_subparsers(dest="command", required=True, metavar="COMMAND")

    s = sub.add_parser("say", parents=[common], help="send a request and follow it")
    s.add_argument("text", help='what you want, e.g. "go to the chair"')
    s.add_argument("--robot", required=True)
    s.add_argument("--no-navigate", action="store_true", help="estimate the goal only")
    s.add_argument("--timeout", type=float, default=900.0, metavar="S", help="%(default)s s")
    s.add_argument(
        "--stop-wait",
        type=float,
        default=30.0,
        metavar="S",
        help="after Ctrl-C, how long to wait for the robot to confirm its stop (%(default)s s)",
    )

    c = sub.add_parser("cancel", parents=[common], help="cancel a request")
    c.add_argument("request_id")
    c.add_argument("--robot", required=True)
    c.add_argument(
        "--wait",
        type=float,
        default=30.0,
        metavar="S",
        help="how long to wait for the robot to confirm its stop (0: not at all; %(default)s s)",
    )

    sub.add_parser("robots", parents=[common], help="list the robots")

    h = sub.add_parser("history", parents=[common], help="list a robot's requests")
    h.add_argument("--robot", required=True)
    h.add_argument("--limit", type=int, default=20, help="requests per page (%(default)s)")
    h.add_argument("--before", type=float, help="the previous page's next_before")

    sub.add_parser("eval", help="run evaluation cases (langnav eval --help)", add_help=False)
    return top


def main(argv: Sequence[str] | None = None) -> None:
    """Entry point of the ``langnav`` command."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["eval"]:
        try:
            from evaluator.cli import main as evaluate
        except ImportError:
            sys.stderr.write("langnav eval needs the langnav-eval package\n")
            raise SystemExit(ExitStatus.USAGE) from None
        evaluate(argv)
        return
    args = parser().parse_args(argv)
    flags = {"url": args.gateway, "api_key": args.api_key}
    try:
        settings = ClientSettings(**{k: v for k, v in flags.items() if v is not None})
    except ValidationError as exc:
        sys.stderr.write(f"langnav: {first_error(exc, 'settings')}\n")
        raise SystemExit(ExitStatus.USAGE) from None
    printer = Printer(args.json)
    outcome = asyncio.run(_run(args, settings, printer))
    printer.outcome(outcome)
    raise SystemExit(outcome.status)


async def _run(args: argparse.Namespace, settings: ClientSettings, printer: Printer) -> Outcome:
    key = settings.api_key.get_secret_value() if settings.api_key else None
    async with Gateway(settings.url, key, timeout=settings.timeout_s) as gateway:
        try:
            return await COMMANDS[args.command](gateway, args, printer)
        except GatewayError as exc:
            return Outcome(exc.status, str(exc))
