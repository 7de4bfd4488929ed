"""The ROS side of a simulated robot behind one small port, on Zenoh or on DDS.

:class:`RosLink` is what a robot node needs of ROS 2: topics to publish CDR on and services
to serve, by ROS name. :class:`ZenohRosLink` puts them straight on the Zenoh keys
zenoh-bridge-ros2dds would give a real robot (``<namespace>/<name>``);
:class:`sim_robot.adapters.dds.RosNode` makes the robot a ROS 2 node on DDS, for a real bridge
to carry to those same keys.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Protocol

from shared import keys
from shared.bus import Bus, Closeable, Query, reply_error
from shared.messages import ErrorCode


class BadRequest(Exception):
    """A service request that cannot be read: the link answers it as the client's error.

    Anything else a handler raises is the simulator's own failure, logged with its traceback
    (an ``internal`` error on Zenoh, no reply on DDS), never blamed on the request.
    """


class RosLink(Protocol):
    """Where a simulated robot's ROS topics and services live; every payload is ROS 2 CDR."""

    @property
    def description(self) -> str:
        """Say where the topics and services are, for logs."""
        ...

    def publisher(
        self, ros_name: str, ros_type: str, *, latched: bool = False
    ) -> Callable[[bytes], None]:
        """Declare a topic (latched: late joiners get the last message); return its publish."""
        ...

    def serve(
        self,
        ros_name: str,
        request_type: str,
        reply_type: str,
        handler: Callable[[bytes], bytes],
        *,
        inline: bool = False,
    ) -> None:
        """Serve a service: ``handler`` maps request CDR to reply CDR, ``BadRequest`` if bad.

        ``inline``: the handler never waits, so the link may run it on its receiving thread.
        """
        ...

    def close(self) -> None:
        """Undeclare every topic and service."""
        ...


class ZenohRosLink:
    """A robot's ROS names on the keys its bridge would use, with no DDS (and no bridge).

    A latched topic is also served as a queryable on its key returning the latest message,
    as langnav's consumers expect of the robot side; a bad request gets an ``invalid_request``
    error reply.
    """

    def __init__(self, bus: Bus, namespace: str) -> None:
        self._bus = bus
        self._namespace = namespace
        self._handles: list[Closeable] = []
        self._lock = threading.Lock()

    @property
    def description(self) -> str:
        """Say where the topics and services are, for logs."""
        return f"Zenoh keys {keys.ros_key(self._namespace, '**')}"

    def key(self, ros_name: str) -> str:
        """Return the Zenoh key of a ROS name."""
        return keys.ros_key(self._namespace, ros_name)

    def publisher(
        self, ros_name: str, ros_type: str, *, latched: bool = False
    ) -> Callable[[bytes], None]:
        """Declare a topic (latched: also a queryable for its latest message); return publish."""
        key = self.key(ros_name)
        if not latched:
            return lambda payload: self._bus.publish(key, payload)
        latest: list[bytes] = []

        def publish(payload: bytes) -> None:
            with self._lock:
                latest[:] = [payload]
            self._bus.publish(key, payload)

        def reply_latest(query: Query) -> None:
            with self._lock:
                last = list(latest)
            for payload in last:  # nothing published yet: no reply, like an empty cache
                query.reply(payload, key=key)

        self._handles.append(self._bus.serve(key, reply_latest))
        return publish

    def serve(
        self,
        ros_name: str,
        request_type: str,
        reply_type: str,
        handler: Callable[[bytes], bytes],
        *,
        inline: bool = False,
    ) -> None:
        """Serve a service as a queryable on its key (``inline``: see ``Bus.serve``)."""

        def on_query(query: Query) -> None:
            try:
                reply = handler(query.payload)
            except BadRequest as exc:
                reply_error(query, ErrorCode.INVALID_REQUEST, f"{query.key}: {exc}")
                return
            query.reply(reply)

        self._handles.append(self._bus.serve(self.key(ros_name), on_query, inline=inline))

    def close(self) -> None:
        """Undeclare the queryables."""
        for handle in self._handles:
            handle.close()
        self._handles = []
