"""ROS 2 on plain DDS, as rmw_cyclonedds_cpp puts it there (no ROS installed).

What a ROS 2 node on CycloneDDS looks like on the wire, and so what zenoh-bridge-ros2dds
expects (it routes nothing that looks otherwise):

- topic ``/x`` is the DDS topic ``rt/x``; service ``/s`` is a request topic ``rq/sRequest`` and
  a reply topic ``rr/sReply``; an action ``/a`` is the services ``/a/_action/send_goal``,
  ``cancel_goal``, ``get_result`` and the topics ``/a/_action/feedback`` and ``status``;
- DDS type names ``pkg::msg::dds_::Type_`` (``pkg::srv::`` and ``pkg::action::`` for theirs);
- every request and reply sample starts with a 16-byte header, the client's writer id (uint64)
  and a sequence number (int64), which the server copies into its reply; then the CDR of the
  request or reply;
- XCDR1 (plain CDR) only;
- each participant publishes on ``ros_discovery_info`` which node owns which of its readers
  and writers (``rmw_dds_common/msg/ParticipantEntitiesInfo``): the bridge finds nodes, and so
  publishers, services and actions, through it.

The DDS types are generated from langnav's ROS definitions (:func:`shared.ros.codec.typestore`), so
discovery carries the real type names and layouts. Samples cross as raw CDR, exactly what
:class:`shared.ros.codec.RosCodec` writes and what the bridge puts on its Zenoh keys: cyclonedds'
typed path (``IdlStruct.deserialize`` of the CDR, then ``write`` serializing it again) costs
~85 ms for one 640x480 RGB + 16UC1 depth pair, as its uint8 sequences go element by element
through Python; the raw write costs ~1.5 ms with the bridge reading (see the sim_robot README).

cyclonedds-python's annotations do not describe the types it builds at run time and its C layer
has no stubs: that boundary is typed ``Any``.
"""

from __future__ import annotations

import importlib
import logging
import re
import struct
import threading
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from concurrent.futures import wait as wait_futures
from dataclasses import dataclass
from typing import Any

from cyclonedds import core, domain, idl, pub, qos, sub, topic
from cyclonedds.idl import types as idl_types

from shared.ros.codec import typestore
from shared.settings import RosDistro
from sim_robot.adapters.ros_link import BadRequest

log = logging.getLogger(__name__)

# The C layer's raw write and take: CDR bytes in and out, no Python object per sample.
_clayer: Any = importlib.import_module("cyclonedds._clayer")
# Type constructors (array[...], sequence[...]) that mypy cannot follow, and an untyped class.
_t: Any = idl_types
_Listener: Any = core.Listener

LOOPBACK_CONFIG = (
    "<CycloneDDS><Domain><General><AllowMulticast>false</AllowMulticast></General>"
    "<Discovery><ParticipantIndex>auto</ParticipantIndex>"
    "<MaxAutoParticipantIndex>32</MaxAutoParticipantIndex>"
    '<Peers><Peer address="localhost"/></Peers></Discovery></Domain></CycloneDDS>'
)
"""A ``CYCLONEDDS_URI`` for unicast discovery over loopback only, as the bridge sets itself up
with ``ros_localhost_only``."""

_NODE_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
_NAMESPACE = re.compile(r"^/([A-Za-z_][A-Za-z0-9_]*(/[A-Za-z_][A-Za-z0-9_]*)*)?$")
_TAKE_ANY = core.SampleState.Any | core.ViewState.Any | core.InstanceState.Any
_TAKE_BATCH = 16
_ENCAPSULATIONS = {b"\x00\x00": ">", b"\x00\x01": "<"}  # CDR_BE, CDR_LE


def ros_topic_name(ros_name: str) -> str:
    """Return the absolute ROS name (``/a/b``) of ``ros_name`` in the root namespace."""
    name = ros_name.strip("/")
    if not name:
        raise ValueError("empty ROS name")
    return f"/{name}"


# ------------------------------------------------------------------ request / reply framing


@dataclass(frozen=True)
class RequestId:
    """The header rmw puts before a request: the client's writer id and a sequence number."""

    writer_guid: int
    sequence: int


def split_header(sample: bytes) -> tuple[RequestId, bytes]:
    """Split a request or reply sample into its header and the request's or reply's own CDR."""
    order = _ENCAPSULATIONS.get(sample[:2])
    if order is None or len(sample) < 20:
        raise ValueError(f"not a ROS 2 service sample ({len(sample)} bytes: {sample[:4].hex()})")
    writer_guid, sequence = struct.unpack_from(f"{order}Qq", sample, 4)
    # The body is aligned from the same origin: the 16-byte header keeps 8-byte alignment.
    return RequestId(writer_guid, sequence), sample[:4] + sample[20:]


def join_header(request: RequestId, cdr: bytes) -> bytes:
    """Build a request or reply sample: the header, then the request's or reply's CDR."""
    order = _ENCAPSULATIONS.get(cdr[:2])
    if order is None or len(cdr) < 4:
        raise ValueError(f"not CDR: {cdr[:4].hex()}")
    header = struct.pack(f"{order}Qq", request.writer_guid, request.sequence)
    return cdr[:4] + header + cdr[4:]


# -------------------------------------------------------------------------------- types


class RosTypes:
    """CycloneDDS types generated from langnav's ROS message definitions of one distro."""

    def __init__(self, distro: RosDistro = RosDistro.JAZZY) -> None:
        self.distro = distro
        self._store = typestore(distro)
        self._cache: dict[str, Any] = {}
        t = _t
        self._base: dict[str, Any] = {
            "bool": bool, "int8": t.int8, "uint8": t.uint8, "byte": t.uint8, "char": t.uint8,
            "int16": t.int16, "uint16": t.uint16, "int32": t.int32, "uint32": t.uint32,
            "int64": t.int64, "uint64": t.uint64, "float32": t.float32, "float64": t.float64,
            "string": str,
        }  # fmt: skip

    @staticmethod
    def dds_name(ros_type: str) -> str:
        """Return the DDS type name rmw uses for a ROS type (``pkg::msg::dds_::Name_``)."""
        package, kind, name = ros_type.split("/")
        if name.startswith("CancelGoal_"):  # kept under msg/ by our codec; a service on the wire
            kind = "srv"
        return f"{package}::{kind}::dds_::{name}_"

    def struct(self, ros_type: str, dds_name: str | None = None) -> Any:
        """Return the IdlStruct class of a ROS type (named ``dds_name`` if given)."""
        name = dds_name or self.dds_name(ros_type)
        if name not in self._cache:
            if ros_type not in self._store.fielddefs:
                raise ValueError(f"unknown ROS type {ros_type!r} for {self.distro}")
            _consts, fields = self._store.fielddefs[ros_type]
            members = {field: self._field(node) for field, node in fields}
            self._cache[name] = idl.make_idl_struct(name.replace(":", "_"), name, members)
        return self._cache[name]

    def body(self, ros_type: str) -> Any:
        """Return a request or reply type under a name of its own, to nest after the header."""
        # Only the outer type's name is on the wire; one type cannot nest its own name.
        return self.struct(ros_type, f"langnav_sim::{ros_type.replace('/', '_')}_body")

    def with_header(self, ros_type: str) -> Any:
        """Return the service sample type: rmw's request header, then the request or reply."""
        key = f"{self.dds_name(ros_type)}+header"
        if key not in self._cache:
            members = {"writer_guid": _t.uint64, "sequence": _t.int64, "body": self.body(ros_type)}
            self._cache[key] = idl.make_idl_struct(
                key.replace(":", "_").replace("+", "_"), self.dds_name(ros_type), members
            )
        return self._cache[key]

    def _field(self, node: tuple[Any, Any]) -> Any:
        kind, detail = node
        if kind.name == "BASE":
            return self._base[detail[0]]
        if kind.name == "NAME":
            return self.struct(detail)
        inner, size = detail
        if kind.name == "ARRAY":
            return _t.array[self._field(inner), size]
        return _t.sequence[self._field(inner)]

    @property
    def gid_size(self) -> int:
        """Bytes of an rmw gid: 24 before Iron (``char[24]``), then 16 (a DDS GUID)."""
        return 24 if self.distro is RosDistro.HUMBLE else 16

    def discovery_types(self) -> tuple[Any, Any, Any]:
        """Return rmw_dds_common's Gid, NodeEntitiesInfo and ParticipantEntitiesInfo."""
        make = idl.make_idl_struct
        gid = make(
            "Gid", "rmw_dds_common::msg::dds_::Gid_", {"data": _t.array[_t.uint8, self.gid_size]}
        )
        node = make(
            "NodeEntitiesInfo",
            "rmw_dds_common::msg::dds_::NodeEntitiesInfo_",
            {
                "node_namespace": str,
                "node_name": str,
                "reader_gid_seq": _t.sequence[gid],
                "writer_gid_seq": _t.sequence[gid],
            },
        )
        participant = make(
            "ParticipantEntitiesInfo",
            "rmw_dds_common::msg::dds_::ParticipantEntitiesInfo_",
            {"gid": gid, "node_entities_info_seq": _t.sequence[node]},
        )
        return gid, node, participant


# --------------------------------------------------------------------------------- node


def _write(writer: Any, payload: bytes) -> None:
    """Write one sample of raw CDR (encapsulation header included)."""
    ret = _clayer.ddspy_write(writer._ref, payload)
    if ret < 0:
        raise core.DDSException(ret, f"writing to {writer.topic.name}")


def _take(reader: Any) -> list[bytes]:
    """Take every sample waiting in ``reader`` as raw CDR."""
    taken: list[bytes] = []
    while True:
        batch = _clayer.ddspy_take(reader._ref, _TAKE_ANY, _TAKE_BATCH)
        if isinstance(batch, int):
            raise core.DDSException(batch, f"taking from {reader.topic.name}")
        taken += [bytes(data) for data, info in batch if info.valid_data]
        if len(batch) < _TAKE_BATCH:
            return taken


class RosNode:
    """One ROS 2 node on a DDS participant of its own, announced on ``ros_discovery_info``.

    Publishers and services take and give ROS 2 CDR (what :class:`shared.ros.codec.RosCodec`
    writes), as on the bridge's Zenoh keys: a ``sim_robot.adapters.ros_link.RosLink``. Service
    handlers run on a worker pool (a handler may wait, e.g. for a navigation to end).
    """

    def __init__(
        self,
        domain_id: int,
        name: str,
        *,
        namespace: str = "/",
        distro: RosDistro = RosDistro.JAZZY,
        workers: int = 64,
    ) -> None:
        if not _NODE_NAME.match(name):
            raise ValueError(f"not a ROS node name: {name!r}")
        if not _NAMESPACE.match(namespace):
            raise ValueError(f"not a ROS namespace: {namespace!r}")
        self.name = name
        self.namespace = namespace
        self.domain_id = domain_id
        self.types = RosTypes(distro)
        self.participant: Any = domain.DomainParticipant(domain_id)
        self._entities: list[Any] = []
        """Topics, readers and writers in creation order (deleted in reverse)."""
        self._readers: list[Any] = []
        self._writers: list[Any] = []
        self._keep: list[Any] = []
        self._lock = threading.Lock()
        self._closed = False
        self._pending: set[Future[None]] = set()
        self._pool = ThreadPoolExecutor(max_workers=workers, thread_name_prefix=f"dds-{name}")
        self._xcdr1 = qos.Policy.DataRepresentation(use_cdrv0_representation=True)
        self._gid, self._node_info, self._participant_info = self.types.discovery_types()
        info_topic = topic.Topic(self.participant, "ros_discovery_info", self._participant_info)
        self._discovery: Any = pub.DataWriter(
            self.participant, info_topic, qos=self.qos(latched=True, depth=1)
        )
        self._entities += [info_topic, self._discovery]
        self.announce()

    @property
    def description(self) -> str:
        """Say where this node is, for logs."""
        full = f"{self.namespace.rstrip('/')}/{self.name}"
        return f"ROS 2 node {full} on DDS domain {self.domain_id}"

    def qos(self, *, latched: bool = False, depth: int = 10) -> Any:
        """Return a ROS-like QoS: reliable, keep last ``depth``, transient local if latched."""
        policy = qos.Policy
        return qos.Qos(
            policy.Reliability.Reliable(max_blocking_time=1_000_000_000),
            policy.Durability.TransientLocal if latched else policy.Durability.Volatile,
            policy.History.KeepLast(depth),
            self._xcdr1,
        )

    def _gid_of(self, entity: Any) -> Any:
        guid: bytes = entity.guid.bytes
        return self._gid(data=list(guid.ljust(self.types.gid_size, b"\0")))

    def announce(self) -> None:
        """Publish this node's readers and writers on ``ros_discovery_info``."""
        with self._lock:
            node = self._node_info(
                node_namespace=self.namespace,
                node_name=self.name,
                reader_gid_seq=[self._gid_of(r) for r in self._readers],
                writer_gid_seq=[self._gid_of(w) for w in self._writers],
            )
            info = self._participant_info(
                gid=self._gid_of(self.participant), node_entities_info_seq=[node]
            )
            # Written under the lock too: two announcements must not land oldest last.
            self._discovery.write(info)

    def _topic(self, name: str, cls: Any) -> Any:
        made = topic.Topic(self.participant, name, cls)
        self._entities.append(made)
        return made

    def publisher(
        self, ros_name: str, ros_type: str, *, latched: bool = False
    ) -> Callable[[bytes], None]:
        """Create a publisher (transient local if ``latched``); return its CDR publish function."""
        cls = self.types.struct(ros_type)
        writer: Any = pub.DataWriter(
            self.participant,
            self._topic(f"rt{ros_topic_name(ros_name)}", cls),
            qos=self.qos(latched=latched, depth=1 if latched else 10),
        )
        with self._lock:
            self._entities.append(writer)
            self._writers.append(writer)
        self.announce()
        return lambda payload: _write(writer, payload)

    def serve(
        self,
        ros_name: str,
        request_type: str,
        reply_type: str,
        handler: Callable[[bytes], bytes],
        *,
        inline: bool = False,
    ) -> None:
        """Serve a service: ``handler`` maps request CDR to reply CDR (``BadRequest``: no reply).

        Every call runs on the node's pool, ``inline`` or not: DDS's listener runs under the
        node's lock, which a handler must not hold.
        """
        del inline
        name = ros_topic_name(ros_name)
        request_topic = self._topic(f"rq{name}Request", self.types.with_header(request_type))
        reply_topic = self._topic(f"rr{name}Reply", self.types.with_header(reply_type))
        writer: Any = pub.DataWriter(self.participant, reply_topic, qos=self.qos())

        def answer(sample: bytes) -> None:
            try:
                request_id, request = split_header(sample)
            except ValueError as exc:
                log.warning("service %s: unreadable sample dropped: %s", name, exc)
                return
            try:
                reply = handler(request)
            except BadRequest as exc:
                # A ROS 2 service has no error reply: the client sees a timeout, as with rclcpp.
                log.warning("service %s: bad request dropped: %s", name, exc)
                return
            # The reply carries the request's header: the client matches it to its call.
            _write(writer, join_header(request_id, reply))

        def run(sample: bytes) -> None:
            try:
                answer(sample)
            except Exception:
                log.exception("service %s failed", name)

        def on_data(reader: Any) -> None:
            # Under the lock: close() deletes the reader once it has set _closed, and a
            # listener call may arrive on DDS's thread at any moment of that.
            with self._lock:
                if self._closed:
                    return
                for sample in _take(reader):
                    future = self._pool.submit(run, sample)
                    self._pending.add(future)
                    future.add_done_callback(self._pending.discard)

        listener = _Listener(on_data_available=on_data)
        reader: Any = sub.DataReader(
            self.participant, request_topic, qos=self.qos(), listener=listener
        )
        with self._lock:
            self._entities += [writer, reader]
            self._keep.append(listener)
            self._readers.append(reader)
            self._writers.append(writer)
        self.announce()

    def close(self, timeout: float = 5.0) -> None:
        """Let running handlers finish (bounded), then delete every entity and the participant."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            pending = list(self._pending)
        _done, late = wait_futures(pending, timeout=timeout)
        if late:
            log.warning("%s: %d service calls still running at close", self.description, len(late))
        self._pool.shutdown(wait=False, cancel_futures=True)
        # cyclonedds-python deletes an entity only in __del__ (idempotent); call it now so the
        # node leaves the DDS network at close, not whenever the garbage collector runs.
        for entity in reversed(self._entities):
            entity.__del__()
        self.participant.__del__()
