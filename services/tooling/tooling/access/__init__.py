"""Who may do what on the bus: identities, their grants, and the routers' access control.

Every process authenticates to the router with a user name and password (Zenoh's
``transport/auth/usrpwd``); the router's ``access_control`` then allows each identity exactly
its grants and denies everything else (``default_permission: deny``). One table, built from the
robot list, feeds both routers: ``python -m tooling.router`` (``make run``, the end-to-end
tests) and zenohd (compose).

- ``policy``: the identities and the table of their grants (:func:`grants`).
- ``routers``: a router's configuration from grants (:func:`router_config`), and routers meshed
  with the edge box's (:class:`MeshedRouter`, :func:`meshed_grants`).
- ``deployment``: a deployment's folder, credentials and configurations (:func:`write_deployment`).
- ``cli``: ``python -m tooling.access generate`` and ``table`` (:func:`permission_table`).

Callers use the names gathered here: ``access.grants(...)``, ``access.CLIENT``.
"""

from tooling.access.cli import (
    main,
    permission_table,
)
from tooling.access.deployment import (
    DICTIONARY,
    EDGE_ZID,
    ROUTER_CONFIG,
    bridge_config,
    bridge_file,
    meshed_file,
    password_file,
    write_credentials,
    write_deployment,
)
from tooling.access.policy import (
    BRIDGE_ROUTES,
    CLIENT,
    COORDINATOR,
    GATEWAY,
    GROUNDING,
    NAVIGATOR,
    SIMULATOR,
    TOOLS,
    VLM,
    Grant,
    Verb,
    bridge_identity,
    grants,
    identities,
    latched_read,
    own_token,
    public_api,
    robot_side,
)
from tooling.access.routers import (
    EDGE_ROUTER,
    VERB_MESSAGES,
    MeshedRouter,
    access_control,
    meshed_grants,
    router_config,
    router_identity,
)

__all__ = [
    "COORDINATOR",
    "NAVIGATOR",
    "GROUNDING",
    "VLM",
    "GATEWAY",
    "CLIENT",
    "TOOLS",
    "SIMULATOR",
    "BRIDGE_ROUTES",
    "bridge_identity",
    "Verb",
    "Grant",
    "latched_read",
    "public_api",
    "own_token",
    "robot_side",
    "grants",
    "identities",
    "VERB_MESSAGES",
    "access_control",
    "router_config",
    "MeshedRouter",
    "EDGE_ROUTER",
    "router_identity",
    "meshed_grants",
    "ROUTER_CONFIG",
    "DICTIONARY",
    "EDGE_ZID",
    "password_file",
    "meshed_file",
    "write_credentials",
    "bridge_file",
    "bridge_config",
    "write_deployment",
    "permission_table",
    "main",
]
