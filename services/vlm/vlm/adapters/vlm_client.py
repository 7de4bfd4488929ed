"""HTTP client of the VLM server: bounded concurrency, timeouts, retries with backoff.

A call is retried only when trying again can help: the connection failed (refused, reset,
connect timeout, closed before an answer), or the server answered 429 or a 5xx other than 501.
Anything else — a 4xx, a read timeout (the server is busy with it; asking again doubles its
load), an unreadable answer — fails at once. Delays double from ``retry_backoff_s``, are
jittered down to half (so clients that failed together do not retry together), are capped at
``retry_backoff_max_s`` and stretched to a server's ``Retry-After`` within that cap.
"""

from __future__ import annotations

import logging
import random
import threading
import time
from types import TracebackType
from typing import Any, Self

from shared.messages import ErrorCode, LocateResult
from vlm.adapters.http_pool import (
    ConnectFailed,
    Disconnected,
    HttpError,
    HttpPool,
    HttpResponse,
    ProxyRefused,
    ReadTimeout,
)
from vlm.config import VlmSettings
from vlm.core import Frame, finish_call, prepare_call
from vlm.errors import VlmError

log = logging.getLogger(__name__)

BODY_QUOTE_CHARS = 200
USER_AGENT = "langnav-vlm/0.1"
_RETRYABLE_ERRORS = (ConnectFailed, Disconnected)


class VlmClient:
    """Locate request targets with one VLM server call each; at most ``max_in_flight`` at once."""

    def __init__(self, settings: VlmSettings) -> None:
        self._settings = settings
        self._config = settings.call_config()
        headers = {
            "Accept": "application/json",
            "Content-Type": "application/json",
            "User-Agent": USER_AGENT,  # some hosted API gateways refuse requests without one
        }
        if settings.api_key is not None:
            headers["Authorization"] = f"Bearer {settings.api_key.get_secret_value()}"
        self._http = HttpPool(
            settings.chat_url,
            headers=headers,
            timeout_s=settings.timeout_s,
            connect_timeout_s=settings.connect_timeout_s,
            max_idle=settings.max_in_flight,
        )
        self._slots = threading.BoundedSemaphore(settings.max_in_flight)
        self._closed = threading.Event()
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
        """Stop waiting between retries and close the connection pool."""
        self._closed.set()
        self._http.close()

    def locate(self, frame: Frame, text: str) -> LocateResult:
        """Ask the VLM which object in ``frame`` (H×W×3 RGB, or encoded) ``text`` refers to."""
        settings = self._settings
        call = prepare_call(self._config, frame, text)
        if not self._slots.acquire(timeout=settings.queue_timeout_s):
            raise VlmError(
                ErrorCode.BUSY,
                f"VLM proxy busy: {settings.max_in_flight} calls in flight for "
                f"{settings.queue_timeout_s:g} s",
            )
        try:
            start = time.perf_counter()
            data = self._post(call.body)
            server_time_s = time.perf_counter() - start
        finally:
            self._slots.release()
        return finish_call(self._config, call, data, server_time_s)

    def _post(self, body: bytes) -> Any:
        """POST ``body``, retrying retryable failures; return the decoded JSON response."""
        attempts = self._settings.max_retries + 1
        started = time.monotonic()
        for attempt in range(1, attempts + 1):
            retry_after: float | None = None
            try:
                response = self._http.post(body)
            except _RETRYABLE_ERRORS as exc:
                error = self._unreachable(exc)
            except ProxyRefused as exc:
                raise self._unreachable(exc) from exc
            except ReadTimeout as exc:
                raise VlmError(
                    ErrorCode.VLM_UNAVAILABLE,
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
            late = time.monotonic() - started + delay > self._settings.retry_window_s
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
            if self._closed.wait(delay):
                raise VlmError(ErrorCode.VLM_UNAVAILABLE, "the VLM client was closed")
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
