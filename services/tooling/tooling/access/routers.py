"""A router's configuration from the grants: endpoints, authentication, access control.

Zenoh checks a message twice, from the router's side: as it comes in from its sender
(``ingress``) and as it goes out to each receiver (``egress``). A grant names the role and
:data:`VERB_MESSAGES` turns it into both halves, so a forged message is refused at the sender,
and a receiver hears only what it may: a put from the coordinator reaches the gateway because
the coordinator may publish the key *and* the gateway may subscribe to it.

A second router (a robot's own, a GPU host's) meshes with the edge box's (:class:`MeshedRouter`):
the identities it serves log in to it instead, it logs in to the edge box's router as
``router-<name>``, and each router keeps its own deny-by-default access control, granting the
other router's session exactly the grants of the identities behind it (:func:`meshed_grants`).
"""

from __future__ import annotations

from collections.abc import Collection, Mapping, Sequence
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, field_validator

from shared import keys
from tooling.access.policy import Grant, Verb

VERB_MESSAGES: dict[Verb, tuple[tuple[str, tuple[str, ...]], ...]] = {
    # A declared publisher only sends once it hears of a subscriber (the bridge's do).
    Verb.PUT: (("ingress", ("put",)), ("egress", ("declare_subscriber",))),
    Verb.SUBSCRIBE: (("ingress", ("declare_subscriber",)), ("egress", ("put",))),
    Verb.QUERY: (("ingress", ("query",)), ("egress", ("reply", "declare_queryable"))),
    Verb.ANSWER: (("ingress", ("declare_queryable", "reply")), ("egress", ("query",))),
    Verb.TOKEN: (("ingress", ("liveliness_token",)),),
    Verb.WATCH: (
        ("ingress", ("liveliness_query", "declare_liveliness_subscriber")),
        ("egress", ("liveliness_token",)),
    ),
}
"""The Zenoh ACL messages and flows each verb needs, seen from the router."""


def access_control(
    granted: Sequence[Grant], *, subjects: Mapping[str, dict[str, Any]] | None = None
) -> dict[str, Any]:
    """Return a router's ``access_control`` section: deny all but the ``granted``.

    Each identity is a subject matched by its user name, unless ``subjects`` says otherwise
    (a meshed router's edge router, matched by its Zenoh ID: it does not log in there).
    """
    merged: dict[tuple[str, str, str], dict[str, None]] = {}
    for grant in granted:
        for flow, messages in VERB_MESSAGES[grant.verb]:
            for message in messages:
                merged.setdefault((grant.identity, flow, message), {}).update(
                    dict.fromkeys(grant.keys)
                )
    rules: list[dict[str, Any]] = []
    owned: dict[str, list[str]] = {}
    for (identity, flow, message), key_exprs in merged.items():
        rule_id = f"{identity}.{flow}.{message}"
        owned.setdefault(identity, []).append(rule_id)
        rules.append(
            {
                "id": rule_id,
                "messages": [message],
                "flows": [flow],
                "permission": "allow",
                "key_exprs": list(key_exprs),
            }
        )
    matched = subjects or {}
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": [{"id": name, **matched.get(name, {"usernames": [name]})} for name in owned],
        "policies": [
            {"id": name, "subjects": [name], "rules": rule_ids} for name, rule_ids in owned.items()
        ],
    }


def router_config(
    granted: Sequence[Grant],
    *,
    listen: Sequence[str],
    dictionary_file: str,
    zid: str | None = None,
    connect: Sequence[str] = (),
    login: tuple[str, str] | None = None,
    subjects: Mapping[str, dict[str, Any]] | None = None,
) -> dict[str, Any]:
    """Return a whole router configuration: endpoints, authentication and access control.

    ``zid``: the router's fixed Zenoh ID; ``connect`` and ``login`` (user, password): the
    router it meshes with and how it authenticates there.
    """
    usrpwd: dict[str, str] = {"dictionary_file": dictionary_file}
    if login is not None:
        usrpwd |= {"user": login[0], "password": login[1]}
    return {
        "mode": "router",
        **({"id": zid} if zid is not None else {}),
        "listen": {"endpoints": list(listen)},
        **({"connect": {"endpoints": list(connect)}} if connect else {}),
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "transport": {"auth": {"usrpwd": usrpwd}},
        "access_control": access_control(granted, subjects=subjects),
    }


class MeshedRouter(BaseModel):
    """A router meshed with the edge box's: a robot's own, or a GPU host's.

    The ``identities`` it serves log in to it, not to the edge box's router (their passwords
    are in its dictionary only); it connects to the edge box's router (``connect``) and logs
    in there as :func:`router_identity`.
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    name: str = Field(min_length=1)
    identities: tuple[str, ...] = Field(min_length=1)
    listen: tuple[str, ...] = ("tcp/0.0.0.0:7447",)
    connect: tuple[str, ...] = Field(min_length=1)
    """The edge box's router, as this router reaches it."""
    dictionary_file: str | None = None
    """Its user dictionary's path as this router sees it; None: the file written here."""

    @field_validator("name")
    @classmethod
    def _chunk(cls, name: str) -> str:
        return keys.chunk(name)


EDGE_ROUTER = "edge-router"
"""The edge box's router, as a meshed router's access control names it."""


def router_identity(name: str) -> str:
    """Return the identity a meshed router logs in to the edge box's router as."""
    return f"router-{keys.chunk(name)}"


def meshed_grants(
    everyone: Sequence[Grant], served: Collection[str], peers: Mapping[str, Collection[str]]
) -> list[Grant]:
    """Return the grants one router of a mesh enforces: those of the identities it ``served``,
    and for each peer router every grant of the identities reached through it, as its own.

    A router so trusts each peer with exactly what lives behind that peer: a meshed router's
    session may publish a camera only if it serves that robot's bridge.
    """
    out = [g for g in everyone if g.identity in served]
    for peer, behind in peers.items():
        out += [Grant(peer, g.verb, g.keys) for g in everyone if g.identity in behind]
    return out
