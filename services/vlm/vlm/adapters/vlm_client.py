"""HTTP client of the VLM server: bounded concurrency, timeouts, retries with backoff.

A call is retried only when trying again can help: the connection failed (refused, reset,
connect timeout, closed before an answer), or the server answered 429 or a 5xx other than 501.
Anything else — a 4xx, a read timeout (the server is busy with it; asking again doubles its
load), an unreadable answer — fails at once. Delays double from ``retry_backoff_s``, are
jittered down to half (so clients that failed together do not retry together), are capped at
``retry_backoff_max_s`` and stretched to a server's ``Retry-After`` within that cap.

Every locate ends within ``deadline_s`` of its start, whatever it is waiting on (a slot, a
retry's delay, the server), and any locate can be abandoned (``locate(abort=…)``): a queued
one never reaches the server, one in flight has its connection closed, freeing its slot.
Errors name the true cause: ``vlm_timeout`` when the server is slower than a bound,
``vlm_unavailable`` when it cannot be reached, drops the connection or answers 5xx (or any
other HTTP error), ``vlm_bad_answer`` when its answer is unreadable.
"""

from __future__ import annotations

import logging
import random
import threading
import time
from collections.abc import Callable, Sequence
from types import TracebackType
from typing import Any, Self

from shared.messages import ChooseResult, ErrorCode, LocateResult, SceneDescription
from vlm.adapters.abort import Abort, AbortReason, Deadlines
from vlm.adapters.http_pool import (
    Aborted,
    ConnectFailed,
    Disconnected,
    HttpError,
    HttpPool,
    HttpResponse,
    ProxyRefused,
    ReadTimeout,
)
from vlm.adapters.transport import Transport
from vlm.config import VlmSettings
from vlm.core import (
    Frame,
    PreparedCall,
    finish_call,
    finish_choose,
    finish_describe,
    prepare_call,
    prepare_choose,
    prepare_describe,
)
from vlm.errors import VlmError

log = logging.getLogger(__name__)

BODY_QUOTE_CHARS = 200
USER_AGENT = "langnav-vlm/0.1"
_RETRYABLE_ERRORS = (ConnectFailed, Disconnected)


class VlmClient:
    """Ask the VLM server, one call per locate, describe or choose; ``max_in_flight`` at once.

    The calls go through ``transport``, by default a pool of keep-alive HTTP connections to
    ``settings.chat_url``.
    """

    def __init__(self, settings: VlmSettings, transport: Transport | None = None) -> None:
        self._settings = settings
        self._config = settings.call_config()
        self._http = transport if transport is not None else http_transport(settings)
        self._slots = _Slots(settings.max_in_flight)
        self._deadlines = Deadlines()
        self._lock = threading.Lock()
        self._calls: set[Abort] = set()
        self._closed = False
        self._random = random.Random()

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def close(self) -> None:
        """Abandon the calls under way and close the connection pool."""
        with self._lock:
            self._closed = True
            calls = list(self._calls)
        for abort in calls:
            abort.fire(AbortReason.CLOSED)
        self._deadlines.close()
        self._http.close()

    def locate(self, frame: Frame, text: str, *, abort: Abort | None = None) -> LocateResult:
        """Ask the VLM which object in ``frame`` (H×W×3 RGB, or encoded) ``text`` refers to.

        ``abort`` abandons the call from another thread (``AbortReason.CANCELED``: raises
        ``INTERRUPTED``); it also fires at the call's deadline.
        """
        call, data, server_time_s = self._exchange(
            "locate", lambda: prepare_call(self._config, frame, text), abort
        )
        return finish_call(self._config, call, data, server_time_s)

    def describe(self, frame: Frame, *, abort: Abort | None = None) -> SceneDescription:
        """Ask the VLM what ``frame`` shows (``abort`` as for :meth:`locate`)."""
        call, data, server_time_s = self._exchange(
            "description", lambda: prepare_describe(self._config, frame), abort
        )
        return finish_describe(self._config, call, data, server_time_s)

    def choose(
        self, text: str, options: Sequence[str], *, abort: Abort | None = None
    ) -> ChooseResult:
        """Ask the VLM (text only) which of ``options`` ``text`` refers to."""
        _, data, server_time_s = self._exchange(
            "choice", lambda: prepare_choose(self._config, text, options), abort
        )
        return finish_choose(self._config, data, options, server_time_s)

    def _exchange(
        self, what: str, prepare: Callable[[], PreparedCall], abort: Abort | None
    ) -> tuple[PreparedCall, Any, float]:
        """Prepare and send one call (``what``: its name in errors) within its deadline; return
        it, the decoded response and the time of the HTTP exchange."""
        settings = self._settings
        abort = abort or Abort()
        started = time.monotonic()
        with self._lock:
            if self._closed:
                abort.fire(AbortReason.CLOSED)
            self._calls.add(abort)
        try:
            if abort.reason is not None:  # cancelled before it came: not even encoded
                raise self._abandoned(abort.reason, what)
            with self._deadlines.watch(abort, started + settings.deadline_s):
                call = prepare()
                self._take_slot(abort, started, what)
                try:
                    start = time.perf_counter()
                    data = self._post(call.body, abort, started, what)
                    server_time_s = time.perf_counter() - start
                finally:
                    self._slots.release()
        finally:
            with self._lock:
                self._calls.discard(abort)
        return call, data, server_time_s

    def _take_slot(self, abort: Abort, started: float, what: str) -> None:
        """Wait for one of the ``max_in_flight`` slots, or raise why there was none."""
        settings = self._settings
        if self._slots.acquire(abort, timeout=settings.queue_timeout_s):
            return
        if abort.reason is None or abort.reason is AbortReason.DEADLINE:
            waited = time.monotonic() - started
            raise VlmError(
                ErrorCode.BUSY,
                f"VLM proxy busy: {settings.max_in_flight} calls in flight for {waited:.3g} s",
            )
        raise self._abandoned(abort.reason, what)

    def _abandoned(self, reason: AbortReason, what: str) -> VlmError:
        settings = self._settings
        if reason is AbortReason.CANCELED:
            return VlmError(
                ErrorCode.INTERRUPTED, f"the {what} was abandoned: its request was cancelled"
            )
        if reason is AbortReason.DEADLINE:
            return VlmError(
                ErrorCode.VLM_TIMEOUT,
                f"VLM server at {settings.base_url} did not answer within the {what} deadline "
                f"of {settings.deadline_s:g} s",
            )
        return VlmError(ErrorCode.VLM_UNAVAILABLE, "the VLM client was closed")

    def _post(self, body: bytes, abort: Abort, started: float, what: str) -> Any:
        """POST ``body``, retrying retryable failures; return the decoded JSON response."""
        attempts = self._settings.max_retries + 1
        for attempt in range(1, attempts + 1):
            retry_after: float | None = None
            try:
                response = self._http.post(body, abort=abort)
            except Aborted as exc:
                raise self._abandoned(exc.reason, what) from None
            except _RETRYABLE_ERRORS as exc:
                error = self._unreachable(exc)
            except ProxyRefused as exc:
                raise self._unreachable(exc) from exc
            except ReadTimeout as exc:
                raise VlmError(
                    ErrorCode.VLM_TIMEOUT,
                    f"VLM server at {self._settings.base_url} did not answer within "
                    f"{self._settings.timeout_s:g} s",
                ) from exc
            else:
                if response.is_success:
                    return self._json(response)
                error = VlmError(
                    ErrorCode.VLM_UNAVAILABLE,
                    f"VLM server answered HTTP {response.status}: {_detail(response)}",
                )
                if not _retryable_status(response.status):
                    raise error
                retry_after = _retry_after(response)
            delay = self._delay(attempt, retry_after)
            # A retry that could only start past the deadline would end as a timeout and hide
            # the failure that made it.
            resumes = time.monotonic() + delay - started
            late = resumes > min(self._settings.retry_window_s, self._settings.deadline_s)
            if attempt == attempts or late:
                if attempt > 1:
                    error = VlmError(error.code, f"{error.message} (after {attempt} attempts)")
                raise error
            log.warning(
                "VLM call attempt %d of %d failed (%s); retrying in %.2f s",
                attempt,
                attempts,
                error.message,
                delay,
            )
            if abort.wait(delay):
                assert abort.reason is not None
                raise self._abandoned(abort.reason, what)
        raise AssertionError("unreachable: the loop returns or raises")

    def _delay(self, attempt: int, retry_after: float | None) -> float:
        settings = self._settings
        ceiling = min(settings.retry_backoff_max_s, settings.retry_backoff_s * 2 ** (attempt - 1))
        delay = self._random.uniform(ceiling / 2, ceiling)
        if retry_after is not None:
            delay = max(delay, min(retry_after, settings.retry_backoff_max_s))
        return delay

    def _unreachable(self, exc: HttpError) -> VlmError:
        return VlmError(
            ErrorCode.VLM_UNAVAILABLE,
            f"VLM server at {self._settings.base_url} unreachable: "
            f"{str(exc) or type(exc).__name__}",
        )

    @staticmethod
    def _json(response: HttpResponse) -> Any:
        try:
            return response.json()
        except ValueError:
            raise VlmError(
                ErrorCode.VLM_BAD_ANSWER,
                f"VLM server sent a non-JSON response: {response.text[:BODY_QUOTE_CHARS]!r}",
            ) from None


def http_transport(settings: VlmSettings) -> HttpPool:
    """The pooled HTTP transport to ``settings.chat_url``, with the client's headers."""
    headers = {
        "Accept": "application/json",
        "Content-Type": "application/json",
        "User-Agent": USER_AGENT,  # some hosted API gateways refuse requests without one
    }
    if settings.api_key is not None:
        headers["Authorization"] = f"Bearer {settings.api_key.get_secret_value()}"
    return HttpPool(
        settings.chat_url,
        headers=headers,
        timeout_s=settings.timeout_s,
        connect_timeout_s=settings.connect_timeout_s,
        max_idle=settings.max_in_flight,
    )


class _Slots:
    """At most ``size`` calls at once; a wait for a slot ends early when its call is abandoned."""

    def __init__(self, size: int) -> None:
        self._free = size
        self._changed = threading.Condition()

    def acquire(self, abort: Abort, *, timeout: float) -> bool:
        """Take a slot within ``timeout`` s; False if none came or ``abort`` fired first."""
        deadline = time.monotonic() + timeout
        with abort.hooked(self._wake), self._changed:
            while self._free == 0 and abort.reason is None:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    return False
                self._changed.wait(remaining)
            if abort.reason is not None:
                return False
            self._free -= 1
            return True

    def release(self) -> None:
        """Give a slot back."""
        with self._changed:
            self._free += 1
            self._changed.notify()

    def _wake(self) -> None:
        with self._changed:
            self._changed.notify_all()


def _retryable_status(status: int) -> bool:
    # 501 Not Implemented will not change on a retry; other 5xx (overload, restart) may.
    return status == 429 or (status >= 500 and status != 501)


def _retry_after(response: HttpResponse) -> float | None:
    value = response.headers.get("retry-after", "").strip()
    # Only the delay-seconds form; an HTTP date is rare from model servers.
    return float(value) if value.isdigit() else None


def _detail(response: HttpResponse) -> str:
    """Return the server's error message (OpenAI, vLLM or Ollama shape), else the body's start."""
    text = response.text
    try:
        data = response.json()
    except ValueError:
        data = None
    if isinstance(data, dict):
        error = data.get("error", data.get("message"))
        if isinstance(error, dict):
            error = error.get("message")
        if isinstance(error, str) and error.strip():
            text = error
    return text[:BODY_QUOTE_CHARS].strip() or response.reason
