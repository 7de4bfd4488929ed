# langnav on an edge box. Copy .env.example to .env, fill in the secrets, then
#   docker compose --profile sim up -d     # everything on the simulator (no robot needed)
#   docker compose --profile robot up -d   # next to a real Nav2, through zenoh-bridge-ros2dds
#   docker compose --profile robot-sim up -d   # the same bridge in front of the simulator on DDS
# (`make up PROFILE=sim|robot`, `make logs`, `make down`). docs/deploy.md explains each setting;
# .env.example documents every variable this file reads. The Python services share one image
# pattern (deploy/Dockerfile, build arg SERVICE = the package) and get their settings as the
# LANGNAV_<SERVICE>_* variables of their Settings classes; a setting left out of .env keeps the
# service's own default. `make compose-check` validates this file with the real Compose CLI.
#
# The bus is least-privilege (docs/security.md): the router authenticates every container as
# its own Zenoh user and allows each only its keys. `make up` first runs `make zenoh-access`,
# which writes deploy/zenoh/secrets/ (never committed) from .env's robot list: the router's
# configuration with its access control, its user dictionary, one password per identity (made
# once, kept) and each robot's bridge configuration. Each container reads only its own password,
# as a Compose secret mounted at /run/secrets/zenoh_password.
name: langnav

x-python-service: &python-service
  restart: unless-stopped
  init: true
  stop_grace_period: 20s
  depends_on:
    router:
      condition: service_healthy
  healthcheck: &python-health
    interval: 15s
    timeout: 8s
    retries: 3
    start_period: 60s
    start_interval: 2s

# Every Python service's image: deploy/Dockerfile with SERVICE = its package. The base image is
# upstream's by default; `make images` (run by `make up`) sets a local stand-in where no
# registry answers (docs/deploy.md, "Images").
x-build: &build
  context: .
  dockerfile: deploy/Dockerfile
  target: runtime
x-build-args: &build-args
  PYTHON_IMAGE: ${LANGNAV_EDGE_PYTHON_IMAGE:-python:3.11-slim-bookworm}

x-zenoh-client: &zenoh-client
  LANGNAV_ZENOH_CONNECT: '["tcp/router:7447"]'
  LANGNAV_ZENOH_PASSWORD_FILE: /run/secrets/zenoh_password

services:
  router:
    image: ${LANGNAV_EDGE_ZENOH_IMAGE:-eclipse/zenoh:1.10.2}
    # The REST plugin serves the admin space on the container's loopback only, for the healthcheck.
    # router.json5 (generated: tooling.access) names /etc/zenoh/secrets/users.txt as its users.
    command: ["-c", "/etc/zenoh/secrets/router.json5", "--rest-http-port", "127.0.0.1:8000"]
    volumes:
      - ./deploy/zenoh/secrets:/etc/zenoh/secrets:ro
    ports:
      # Loopback by default (the bridge on this host, local apps); 0.0.0.0:7447 lets the bridges
      # of other robots and other apps on the network in.
      - "${LANGNAV_EDGE_ROUTER_BIND:-127.0.0.1:7447}:7447"
    restart: unless-stopped
    healthcheck:
      test: ["CMD", "wget", "-q", "-O", "/dev/null", "http://127.0.0.1:8000/@/local/router"]
      interval: 10s
      timeout: 5s
      retries: 3
      start_period: 20s
      start_interval: 1s

  vlm:
    <<: *python-service
    build: { <<: *build, args: { <<: *build-args, SERVICE: vlm } }
    image: langnav/vlm:${LANGNAV_EDGE_TAG:-latest}
    secrets: [{ source: zenoh_vlm, target: zenoh_password }]
    # A VLM server on this host itself (Ollama, llama.cpp, or profile robot-sim's simulator) is
    # http://host.docker.internal:<port>/v1 from the container.
    extra_hosts: ["host.docker.internal:host-gateway"]
    environment:
      <<: *zenoh-client
      LANGNAV_ZENOH_USER: vlm
      LANGNAV_VLM_BASE_URL: ${LANGNAV_VLM_BASE_URL:-http://sim_robot:8001/v1}
      LANGNAV_VLM_API_KEY: ${LANGNAV_VLM_API_KEY:?set LANGNAV_VLM_API_KEY in .env (any value for a server without keys)}
      LANGNAV_VLM_MODEL:
      LANGNAV_VLM_TIMEOUT_S:
      LANGNAV_VLM_MAX_IN_FLIGHT:
      LANGNAV_VLM_MIN_PIXELS:
      LANGNAV_VLM_MAX_PIXELS:
      LANGNAV_VLM_STRUCTURED_OUTPUT:
      LANGNAV_VLM_LOG_LEVEL: ${LANGNAV_EDGE_LOG_LEVEL:-INFO}
    healthcheck:
      <<: *python-health
      test: ["CMD", "python", "-m", "shared.health", "vlm"]

  grounding:
    <<: *python-service
    build: { <<: *build, args: { <<: *build-args, SERVICE: grounding } }
    image: langnav/grounding:${LANGNAV_EDGE_TAG:-latest}
    secrets: [{ source: zenoh_grounding, target: zenoh_password }]
    environment:
      <<: *zenoh-client
      LANGNAV_ZENOH_USER: grounding
      LANGNAV_GROUNDING_ROBOTS: '${LANGNAV_EDGE_ROBOTS:-[{"name": "bot1"}]}'
      LANGNAV_GROUNDING_METHOD:
      LANGNAV_GROUNDING_STANDOFFS:
      LANGNAV_GROUNDING_DEFAULT_STANDOFF_M:
      LANGNAV_GROUNDING_WINDOW_RADIUS:
      LANGNAV_GROUNDING_LOG_LEVEL: ${LANGNAV_EDGE_LOG_LEVEL:-INFO}
    healthcheck:
      <<: *python-health
      test: ["CMD", "python", "-m", "shared.health", "grounding"]

  navigator:
    <<: *python-service
    build: { <<: *build, args: { <<: *build-args, SERVICE: navigator } }
    image: langnav/navigator:${LANGNAV_EDGE_TAG:-latest}
    secrets: [{ source: zenoh_navigator, target: zenoh_password }]
    environment:
      <<: *zenoh-client
      LANGNAV_ZENOH_USER: navigator
      LANGNAV_NAVIGATOR_ROBOTS: '${LANGNAV_EDGE_ROBOTS:-[{"name": "bot1"}]}'
      LANGNAV_NAVIGATOR_SEND_GOAL_TIMEOUT_S:
      LANGNAV_NAVIGATOR_RESULT_TIMEOUT_S:
      LANGNAV_NAVIGATOR_CANCEL_TIMEOUT_S:
      LANGNAV_NAVIGATOR_LOG_LEVEL: ${LANGNAV_EDGE_LOG_LEVEL:-INFO}
    healthcheck:
      <<: *python-health
      test: ["CMD", "python", "-m", "shared.health", "navigator"]

  coordinator:
    <<: *python-service
    build: { <<: *build, args: { <<: *build-args, SERVICE: coordinator } }
    image: langnav/coordinator:${LANGNAV_EDGE_TAG:-latest}
    secrets: [{ source: zenoh_coordinator, target: zenoh_password }]
    depends_on:
      router:
        condition: service_healthy
      vlm:
        condition: service_healthy
      grounding:
        condition: service_healthy
      navigator:
        condition: service_healthy
      # With the sim profile, start after the simulator so the start-up queries of the latched
      # topics (tf_static, camera_info) find it.
      sim_robot:
        condition: service_healthy
        required: false
    environment:
      <<: *zenoh-client
      LANGNAV_ZENOH_USER: coordinator
      LANGNAV_COORDINATOR_ROBOTS: '${LANGNAV_EDGE_ROBOTS:-[{"name": "bot1"}]}'
      LANGNAV_COORDINATOR_VLM_TIMEOUT_S:
      LANGNAV_COORDINATOR_NAVIGATION_TIMEOUT_S:
      LANGNAV_COORDINATOR_FRAME_MAX_AGE_S:
      LANGNAV_COORDINATOR_BUSY_POLICY:
      LANGNAV_COORDINATOR_GROUNDING_METHOD:
      LANGNAV_COORDINATOR_JOURNAL_PATH: /var/lib/langnav/coordinator/journal.sqlite3
      LANGNAV_COORDINATOR_LOG_LEVEL: ${LANGNAV_EDGE_LOG_LEVEL:-INFO}
    # The request journal outlives the container: records answer again after a restart.
    volumes:
      - coordinator-journal:/var/lib/langnav
    healthcheck:
      <<: *python-health
      test: ["CMD", "python", "-m", "shared.health", "coordinator"]

  gateway:
    <<: *python-service
    build: { <<: *build, args: { <<: *build-args, SERVICE: gateway } }
    image: langnav/gateway:${LANGNAV_EDGE_TAG:-latest}
    secrets: [{ source: zenoh_gateway, target: zenoh_password }]
    depends_on:
      router:
        condition: service_healthy
      coordinator:
        condition: service_healthy
    environment:
      <<: *zenoh-client
      LANGNAV_ZENOH_USER: gateway
      LANGNAV_GATEWAY_HOST: 0.0.0.0
      LANGNAV_GATEWAY_PORT: "8000"
      LANGNAV_GATEWAY_API_KEY: ${LANGNAV_GATEWAY_API_KEY:?set LANGNAV_GATEWAY_API_KEY in .env}
      LANGNAV_GATEWAY_API_KEYS:
      LANGNAV_GATEWAY_ALLOWED_ORIGINS:
      LANGNAV_GATEWAY_SUBMIT_RATE_PER_S:
      LANGNAV_GATEWAY_SUBMIT_BURST:
      LANGNAV_GATEWAY_QUERY_TIMEOUT_S:
      LANGNAV_GATEWAY_ROBOTS: '${LANGNAV_EDGE_ROBOTS:-[{"name": "bot1"}]}'
      LANGNAV_GATEWAY_LOG_LEVEL: ${LANGNAV_EDGE_LOG_LEVEL:-INFO}
    ports:
      - "${LANGNAV_EDGE_GATEWAY_BIND:-0.0.0.0:8000}:8000"
    healthcheck:
      <<: *python-health
      # Liveness: the gateway serves. Its /health is readiness (503 until every service and
      # robot answers): a healthcheck on it would fail a robot profile started before its robot.
      test: ["CMD", "python", "-m", "shared.health", "--url", "http://127.0.0.1:8000/health/live"]

  # --- profile sim: the simulated robot, its Nav2 stand-in and its VLM server -------------------
  sim_robot:
    <<: *python-service
    profiles: ["sim"]
    build: { <<: *build, args: { <<: *build-args, SERVICE: sim_robot } }
    image: langnav/sim_robot:${LANGNAV_EDGE_TAG:-latest}
    secrets: [{ source: zenoh_sim_robot, target: zenoh_password }]
    environment: &sim-environment
      <<: *zenoh-client
      LANGNAV_ZENOH_USER: sim_robot
      LANGNAV_SIM_ROBOTS: '${LANGNAV_EDGE_ROBOTS:-[{"name": "bot1"}]}'
      LANGNAV_SIM_VLM_HOST: 0.0.0.0
      LANGNAV_SIM_VLM_PORT: "8001"
      LANGNAV_SIM_WORLD:
      LANGNAV_SIM_START_POSES:
      LANGNAV_SIM_SPEED:
      LANGNAV_SIM_FRAME_RATE:
      LANGNAV_SIM_LOG_LEVEL: ${LANGNAV_EDGE_LOG_LEVEL:-INFO}
    healthcheck:
      <<: *python-health
      # Tokens are named after the simulated robots, not the host: any instance will do.
      test:
        - CMD
        - python
        - -m
        - shared.health
        - sim_robot
        - --instance
        - "*"
        - --url
        - http://127.0.0.1:8001/health

  # --- profile robot-sim: the simulator as a robot on DDS, in front of the bridge -----------------
  # Stands in for a robot's computer: the simulator in `dds` mode, its robot a ROS 2 node on
  # CycloneDDS (domain ROS_DOMAIN_ID) in the host's network, where profile robot's bridge finds
  # it by DDS discovery as it finds a real Nav2 (docs/deploy.md, "Rehearse on the simulator").
  # Only its own keys (its token, pose, state) go to the router directly, through the port
  # published on this host's loopback; its VLM server listens on the host's
  # LANGNAV_EDGE_SIM_VLM_PORT (vlm: LANGNAV_VLM_BASE_URL=http://host.docker.internal:8001/v1).
  robot_sim:
    <<: *python-service
    profiles: ["robot-sim"]
    build: { <<: *build, args: { <<: *build-args, SERVICE: sim_robot } }
    image: langnav/sim_robot:${LANGNAV_EDGE_TAG:-latest}
    network_mode: host
    secrets: [{ source: zenoh_sim_robot, target: zenoh_password }]
    environment:
      <<: *sim-environment
      LANGNAV_ZENOH_CONNECT: '["tcp/${LANGNAV_EDGE_BRIDGE_ROUTER:-127.0.0.1:7447}"]'
      LANGNAV_SIM_ROS_TRANSPORT: dds
      LANGNAV_SIM_DDS_DOMAIN: ${ROS_DOMAIN_ID:-0}
      LANGNAV_SIM_VLM_PORT: ${LANGNAV_EDGE_SIM_VLM_PORT:-8001}
    healthcheck:
      <<: *python-health
      test:
        - CMD
        - python
        - -m
        - shared.health
        - sim_robot
        - --instance
        - "*"
        - --url
        - http://127.0.0.1:${LANGNAV_EDGE_SIM_VLM_PORT:-8001}/health

  # --- profile robot: zenoh-bridge-ros2dds next to Nav2 (CycloneDDS) ------------------------------
  bridge:
    profiles: ["robot", "robot-sim"]
    image: ${LANGNAV_EDGE_BRIDGE_IMAGE:-eclipse/zenoh-bridge-ros2dds:1.10.2}
    # DDS discovery is UDP multicast on the robot's network: the bridge needs the host's network.
    # It reaches the router through the port published on this host's loopback.
    network_mode: host
    restart: unless-stopped
    depends_on:
      router:
        condition: service_healthy
      # langnav subscribes before the bridge routes the robot's latched topics (/tf_static,
      # /map): the bridge then forwards their DDS history to the subscribers present. (Its
      # cache answers late joiners on <key>/@adv/pub/** only, which langnav does not ask yet.)
      coordinator:
        condition: service_healthy
    environment:
      ROS_DISTRO: ${ROS_DISTRO:-jazzy}
      ROS_DOMAIN_ID: ${ROS_DOMAIN_ID:-0}
    command:
      - -c
      - /etc/zenoh/bridge.json5
      - --namespace
      - /${LANGNAV_EDGE_ROBOT_NAMESPACE:-bot1}
      - --connect
      - tcp/${LANGNAV_EDGE_BRIDGE_ROUTER:-127.0.0.1:7447}
      - --rest-http-port
      - 127.0.0.1:${LANGNAV_EDGE_BRIDGE_ADMIN_PORT:-8002}
    volumes:
      # deploy/bridge/bridge.json5 with this robot's Zenoh user and password (`make zenoh-access`).
      - type: bind
        source: ./deploy/zenoh/secrets/bridge-${LANGNAV_EDGE_ROBOT_NAMESPACE:-bot1}.json5
        target: /etc/zenoh/bridge.json5
        read_only: true
        bind: { create_host_path: false }
    healthcheck:
      # The bridge's own view of the ROS graph, through its admin space.
      test:
        - CMD
        - wget
        - -q
        - -O
        - /dev/null
        - http://127.0.0.1:${LANGNAV_EDGE_BRIDGE_ADMIN_PORT:-8002}/@/local/ros2/node/**
      interval: 10s
      timeout: 5s
      retries: 3
      start_period: 20s
      start_interval: 1s

# One password per identity, written by `make zenoh-access` (tooling.access); each container
# gets its own at /run/secrets/zenoh_password.
secrets:
  zenoh_vlm: { file: ./deploy/zenoh/secrets/vlm.password }
  zenoh_grounding: { file: ./deploy/zenoh/secrets/grounding.password }
  zenoh_navigator: { file: ./deploy/zenoh/secrets/navigator.password }
  zenoh_coordinator: { file: ./deploy/zenoh/secrets/coordinator.password }
  zenoh_gateway: { file: ./deploy/zenoh/secrets/gateway.password }
  zenoh_sim_robot: { file: ./deploy/zenoh/secrets/sim_robot.password }

volumes:
  # The coordinator's request journal (SQLite); `docker compose down -v` forgets it.
  coordinator-journal: {}
