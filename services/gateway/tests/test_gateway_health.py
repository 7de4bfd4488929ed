"""/health reports each service (liveliness tokens) and each robot's camera (its status), and is
only ``ok`` (200) when a request could be served now (issue 13, item 2); /health/live answers
200 while the gateway serves (issue 15)."""

from __future__ import annotations

from gateway.core.health import assess_health
from shared import keys
from shared.messages import RobotStatus

ALL_ALIVE = {
    "coordinator": {"alive": True, "instances": 1},
    "vlm": {"alive": True, "instances": 1},
    "grounding": {"alive": True, "instances": 1},
    "navigator": {"alive": True, "instances": 1},
}


def test_health_is_ok_when_every_service_lives_and_every_robot_has_frames(client):
    response = client.get("/health")
    assert response.status_code == 200
    assert response.json() == {
        "status": "ok",
        "coordinators": 1,
        "services": ALL_ALIVE,
        "robots": {
            "bot1": {"frames_ok": True, "active_request": None},
            "bot2": {"frames_ok": True, "active_request": None},
        },
        "problems": [],
    }


def test_a_dead_service_makes_health_503(client, coordinator):
    coordinator.peer_tokens["vlm"].close()
    response = client.get("/health")
    assert response.status_code == 503
    body = response.json()
    assert body["status"] == "degraded"
    assert body["services"]["vlm"] == {"alive": False, "instances": 0}
    assert body["problems"] == ["no vlm service is alive"]


def test_a_robot_without_frames_makes_health_503(client, coordinator):
    coordinator.frames_ok["bot2"] = False
    response = client.get("/health")
    assert response.status_code == 503
    body = response.json()
    assert body["robots"]["bot2"]["frames_ok"] is False
    assert body["problems"] == ["bot2 has no camera frames yet"]
    coordinator.frames_ok["bot2"] = True
    assert client.get("/health").status_code == 200


def test_no_coordinator_makes_health_503(make_client, settings, bus):
    tokens = [bus.declare_token(keys.alive(s, "x")) for s in ("vlm", "grounding", "navigator")]
    response = make_client(settings).get("/health")
    assert response.status_code == 503
    body = response.json()
    assert body["coordinators"] == 0 and body["robots"] == {}
    assert body["problems"] == ["no coordinator service is alive"]
    for token in tokens:
        token.close()


def test_health_needs_no_key(make_client, coordinator):
    from gateway.config import GatewaySettings

    assert make_client(GatewaySettings(api_key="k")).get("/health").status_code == 200


def test_liveness_answers_while_the_gateway_serves_whatever_is_behind_it(make_client, settings):
    from gateway.config import GatewaySettings

    # Nothing behind the gateway: not ready, but alive (the container healthcheck's probe).
    gateway = make_client(settings)
    assert gateway.get("/health").status_code == 503
    live = gateway.get("/health/live")
    assert live.status_code == 200 and live.json() == {"status": "live"}
    assert make_client(GatewaySettings(api_key="k")).get("/health/live").status_code == 200


def test_assess_health_counts_instances_and_ignores_other_tokens():
    tokens = [
        keys.alive("navigator", "a"),
        keys.alive("navigator", "b"),
        keys.alive("navigator", "b"),  # the same token seen twice
        keys.alive("gateway", "g"),
        keys.alive("sim_robot", "bot1"),
    ]
    health = assess_health(tokens, [RobotStatus(robot="bot1", frames_ok=True)])
    assert health.services["navigator"].instances == 2
    assert health.problems == [
        "no coordinator service is alive",
        "no vlm service is alive",
        "no grounding service is alive",
    ]
    full = [keys.alive(s, "1") for s in ("coordinator", "vlm", "grounding", "navigator")]
    assert assess_health(full, []).problems == ["no robot status answered"]
    assert assess_health(full, [RobotStatus(robot="bot1", frames_ok=True)]).status == "ok"
