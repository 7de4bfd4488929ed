"""The ``Bus`` on a real Zenoh session, and the session/router configuration."""

from __future__ import annotations

import json
import logging
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import zenoh

from shared.bus import Cancellation, Closeable, Query, Reply, Sample, internal_error_reply
from shared.settings import ZenohSettings

log = logging.getLogger(__name__)


def zenoh_config(settings: ZenohSettings, base: zenoh.Config | None = None) -> zenoh.Config:
    """Build a session config (on ``base``): mode, endpoints and credentials from settings,
    multicast scouting off."""
    conf = base if base is not None else zenoh.Config()
    conf.insert_json5("mode", json.dumps(settings.mode))
    if settings.mode == "router":
        conf.insert_json5("listen/endpoints", json.dumps(settings.listen))
    else:
        conf.insert_json5("connect/endpoints", json.dumps(settings.connect))
        if settings.listen:
            conf.insert_json5("listen/endpoints", json.dumps(settings.listen))
    conf.insert_json5("scouting/multicast/enabled", "false")
    password = settings.password()
    if settings.user is not None and password is not None:
        conf.insert_json5("transport/auth/usrpwd/user", json.dumps(settings.user))
        conf.insert_json5("transport/auth/usrpwd/password", json.dumps(password))
    return conf


def open_session(settings: ZenohSettings) -> zenoh.Session:
    """Open a Zenoh session as configured (client of the router by default).

    Raises ``zenoh.ZError`` naming the router and the identity when it cannot join: a router
    with access control closes the link of an unknown user or a wrong password, which Zenoh
    reports as an endpoint it could not connect to.
    """
    conf = zenoh_config(settings)
    try:
        return zenoh.open(conf)
    except zenoh.ZError as exc:
        who = f"as {settings.user!r}" if settings.user else "without credentials"
        raise zenoh.ZError(
            f"cannot join the Zenoh router at {', '.join(settings.connect)} {who} "
            f"(is it up, and are LANGNAV_ZENOH_USER / LANGNAV_ZENOH_PASSWORD_FILE right?): {exc}"
        ) from exc


class _Declared:
    def __init__(self, entity: Any) -> None:
        self._entity = entity

    def close(self) -> None:
        try:
            self._entity.undeclare()
        except zenoh.ZError:  # already undeclared, or the session closed first
            pass


class _ZenohQuery:
    def __init__(self, query: zenoh.Query, reply_key: str) -> None:
        self._query = query
        self._reply_key = reply_key
        self.key = str(query.key_expr)
        self.payload = query.payload.to_bytes() if query.payload is not None else b""
        self.attachment = query.attachment.to_bytes() if query.attachment is not None else None

    def reply(
        self,
        payload: bytes,
        *,
        key: str | None = None,
        attachment: bytes | None = None,
        encoding: str | None = None,
    ) -> None:
        self._query.reply(
            key or self._reply_key,
            payload,
            attachment=attachment,
            encoding=zenoh.Encoding(encoding) if encoding else None,
        )

    def reply_err(self, payload: bytes) -> None:
        self._query.reply_err(payload, encoding=zenoh.Encoding.APPLICATION_JSON)


class ZenohBus:
    """``Bus`` over a Zenoh session; queryable handlers run on a bounded worker pool (or,
    ``inline``, on the session's receiving thread)."""

    def __init__(self, session: zenoh.Session, *, workers: int = 16) -> None:
        self.session = session
        self._pool = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="bus")

    def publish(
        self,
        key: str,
        payload: bytes,
        *,
        attachment: bytes | None = None,
        encoding: str | None = None,
        reliable: bool = False,
    ) -> None:
        # Zenoh's default for a put drops it when the link's queue is full (a burst of events
        # faster than the network thread sends them lost some).
        self.session.put(
            key,
            payload,
            attachment=attachment,
            encoding=zenoh.Encoding(encoding) if encoding else None,
            congestion_control=zenoh.CongestionControl.BLOCK if reliable else None,
        )

    def subscribe(self, key: str, callback: Callable[[Sample], None]) -> Closeable:
        def on_sample(sample: zenoh.Sample) -> None:
            try:
                callback(
                    Sample(
                        key=str(sample.key_expr),
                        payload=sample.payload.to_bytes(),
                        attachment=sample.attachment.to_bytes()
                        if sample.attachment is not None
                        else None,
                        encoding=str(sample.encoding),
                    )
                )
            except Exception:
                log.exception("subscriber callback failed on %s", sample.key_expr)

        return _Declared(self.session.declare_subscriber(key, on_sample))

    def serve(
        self, key: str, handler: Callable[[Query], None], *, inline: bool = False
    ) -> Closeable:
        wild = "*" in key or "$" in key

        def run(query: zenoh.Query) -> None:
            with query:
                wrapped = _ZenohQuery(query, reply_key=str(query.key_expr) if wild else key)
                try:
                    handler(wrapped)
                except Exception:
                    log.exception("queryable handler failed on %s", key)
                    wrapped.reply_err(internal_error_reply())

        def on_query(query: zenoh.Query) -> None:
            # Never block Zenoh's own thread: handlers may wait on other services.
            self._pool.submit(run, query)

        # A queryable on a concrete key answers it completely, so a query for that key goes to
        # one instance (the nearest), not to every replica of a service.
        return _Declared(
            self.session.declare_queryable(key, run if inline else on_query, complete=not wild)
        )

    def query(
        self,
        key: str,
        payload: bytes | None = None,
        *,
        attachment: bytes | None = None,
        timeout: float,
        accept_any_key: bool = False,
        cancel: Cancellation | None = None,
    ) -> list[Reply]:
        token: zenoh.CancellationToken | None = None
        if cancel is not None:
            token = zenoh.CancellationToken()
            cancel.on_cancel(token.cancel)
        replies: list[Reply] = []
        try:
            answers = self.session.get(
                key,
                payload=payload,
                attachment=attachment,
                timeout=timeout,
                target=zenoh.QueryTarget.BEST_MATCHING,
                accept_replies=zenoh.ReplyKeyExpr.ANY if accept_any_key else None,
                cancellation_token=token,
            )
        except zenoh.ZError:
            # Zenoh refuses to start a query whose token is cancelled already.
            if cancel is not None and cancel.cancelled:
                return replies
            raise
        for reply in answers:
            if reply.ok is not None:
                s = reply.ok
                replies.append(
                    Reply(
                        key=str(s.key_expr),
                        payload=s.payload.to_bytes(),
                        ok=True,
                        attachment=s.attachment.to_bytes() if s.attachment is not None else None,
                    )
                )
            elif reply.err is not None:
                replies.append(Reply(key=key, payload=reply.err.payload.to_bytes(), ok=False))
        return replies

    def declare_token(self, key: str) -> Closeable:
        return _Declared(self.session.liveliness().declare_token(key))

    def watch_tokens(self, key: str, callback: Callable[[str, bool], None]) -> Closeable:
        def on_sample(sample: zenoh.Sample) -> None:
            try:
                callback(str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT)
            except Exception:
                log.exception("liveliness callback failed on %s", sample.key_expr)

        return _Declared(self.session.liveliness().declare_subscriber(key, on_sample, history=True))

    def alive(self, key: str, *, timeout: float) -> list[str]:
        return [
            str(r.ok.key_expr)
            for r in self.session.liveliness().get(key, timeout=timeout)
            if r.ok is not None
        ]

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)
