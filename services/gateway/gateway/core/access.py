"""Who gets in: loopback binds, API keys in constant time, origins, JSON-only posts, rate limits."""

from __future__ import annotations

import hashlib
import hmac
import ipaddress
import math
from collections import OrderedDict
from collections.abc import Mapping, Sequence
from urllib.parse import urlsplit

from gateway.core.errors import ApiError
from shared.messages import ErrorCode


def is_loopback(host: str) -> bool:
    """Whether binding ``host`` keeps the gateway on this machine."""
    if host.lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False  # a host name, or "" (every interface)


def _digest(key: str) -> bytes:
    # Equal-length digests: comparing them tells nothing about a key's length.
    return hashlib.sha256(key.encode("utf-8", "surrogatepass")).digest()


class KeyRing:
    """The API keys by client name, checked in constant time."""

    def __init__(self, keys: Mapping[str, str]) -> None:
        self._digests = {name: _digest(key) for name, key in keys.items()}

    @property
    def open(self) -> bool:
        """Whether no key is configured (every client is let in)."""
        return not self._digests

    def identify(self, presented: str | None) -> str | None:
        """Return the name of the client whose key is ``presented``, or None.

        Every key is compared, whichever matches, so the time taken does not tell which
        (or whether any) key begins like the one presented.
        """
        if presented is None:
            return None
        digest = _digest(presented)
        found = None
        for name, expected in self._digests.items():
            if hmac.compare_digest(digest, expected):
                found = name
        return found


def bearer_token(authorization: str | None) -> str | None:
    """Return the token of an ``Authorization: Bearer <token>`` header, if it is one."""
    if authorization is None:
        return None
    scheme, _, token = authorization.strip().partition(" ")
    return token.strip() or None if scheme.lower() == "bearer" else None


def origin_allowed(origin: str | None, host: str | None, allowed: Sequence[str]) -> bool:
    """Whether a browser page of ``origin`` may talk to the gateway reached as ``host``.

    No ``Origin`` header: not a browser (browsers always send it on websockets). Otherwise the
    page must come from the gateway itself (same host and port) or be listed in ``allowed``.
    """
    if origin is None:
        return True
    origin = origin.strip().rstrip("/").lower()
    if origin in (a.strip().rstrip("/").lower() for a in allowed):
        return True
    try:
        parts = urlsplit(origin)
    except ValueError:
        return False
    return (
        parts.scheme in ("http", "https")
        and host is not None
        and parts.netloc == host.strip().lower()
        and not parts.path
    )


def is_json_media_type(content_type: str | None) -> bool:
    """Whether a ``Content-Type`` header says ``application/json`` (parameters aside)."""
    if content_type is None:
        return False
    return content_type.split(";", 1)[0].strip().lower() == "application/json"


class RateLimiter:
    """A token bucket per client: ``rate`` submissions a second, bursts of ``burst``.

    Pure: the caller passes the clock. At most ``max_clients`` buckets are kept; the least
    recently seen client is forgotten first (it starts again with a full bucket).
    """

    def __init__(self, rate: float, burst: int, *, max_clients: int = 10_000) -> None:
        self.rate = rate
        self.burst = burst
        self._max_clients = max_clients
        self._buckets: OrderedDict[str, tuple[float, float]] = OrderedDict()

    def take(self, client: str, now: float) -> float:
        """Take one submission for ``client``: 0 when allowed, else seconds until it would be."""
        tokens, stamp = self._buckets.pop(client, (float(self.burst), now))
        tokens = min(float(self.burst), tokens + max(0.0, now - stamp) * self.rate)
        wait = 0.0
        if tokens >= 1.0:
            tokens -= 1.0
        else:
            wait = (1.0 - tokens) / self.rate
        self._buckets[client] = (tokens, now)
        while len(self._buckets) > self._max_clients:
            self._buckets.popitem(last=False)
        return wait

    def refusal(self, wait: float) -> ApiError:
        """The 429 for a client that has to wait ``wait`` seconds."""
        return ApiError(
            ErrorCode.RATE_LIMITED,
            f"too many submissions: at most {self.rate:g} a second (bursts of {self.burst}); "
            f"retry in {wait:.1f} s",
            headers={"Retry-After": str(max(1, math.ceil(wait)))},
        )
