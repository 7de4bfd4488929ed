# langnav — `make run` starts the whole system on the simulator, `make test` runs every check.
# Both set up what they need from this repository alone: a pinned uv in .tools/, then the locked
# virtualenv in .venv/ (uv.lock), using the machine's own Python 3.11+.

SHELL := /bin/bash
PYTHON ?= python3
UV_VERSION := 0.13.8
TOOLS := .tools
UV := $(TOOLS)/bin/uv
VENV := .venv
export UV_PYTHON_DOWNLOADS := never
export UV_PYTHON_PREFERENCE := only-system
export UV_PROJECT_ENVIRONMENT := $(VENV)
PYPROJECTS := pyproject.toml shared/pyproject.toml $(wildcard services/*/pyproject.toml)

# Tools built from package registries, cached outside the repository (a clone or CI run reuses
# them): the Compose CLI (`make test` validates compose.yaml with it), the Zenoh router zenohd and
# our zenoh-bridge-ros2dds build (`make test` builds both when missing and runs their tests).
# Heavy builds run at nice 19 on two jobs: this machine has two cores.
LANGNAV_CACHE ?= $(or $(XDG_CACHE_HOME),$(HOME)/.cache)/langnav
COMPOSE_VERSION := v5.6.0
ZENOH_VERSION := 1.10.2
export LANGNAV_COMPOSE_CLI ?= $(LANGNAV_CACHE)/bin/docker-compose-$(COMPOSE_VERSION)
export LANGNAV_ZENOHD ?= $(LANGNAV_CACHE)/zenohd-$(ZENOH_VERSION)/bin/zenohd
export LANGNAV_BRIDGE ?= $(LANGNAV_CACHE)/bridge-$(ZENOH_VERSION)/bin/langnav-bridge-ros2dds
# zenohd's REST plugin, beside zenohd (where zenohd looks for plugins): the router image needs it.
export LANGNAV_ZENOH_REST ?= $(LANGNAV_CACHE)/zenohd-$(ZENOH_VERSION)/bin/libzenoh_plugin_rest.so
export CARGO_BUILD_JOBS ?= 2

.PHONY: setup run test lint typecheck unit e2e browser fuzz eval bench clean compose-cli compose-check zenohd bridge \
	zenoh-access up down logs engine images containers zenoh-rest

$(UV):
	$(PYTHON) -m venv $(TOOLS)
	$(TOOLS)/bin/pip install --quiet --disable-pip-version-check uv==$(UV_VERSION)

$(VENV)/.synced: $(UV) uv.lock $(PYPROJECTS)
	$(UV) sync --locked
	touch $@

setup: $(VENV)/.synced

# The launcher's flags: make run RUN_ARGS="--world house --robot bot1 --robot bot2".
RUN_ARGS ?=
run: setup
	$(VENV)/bin/python -m tooling.stack $(RUN_ARGS)

lint: setup
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(VENV)/bin/lint-imports --no-cache

# The tests too, at the strictness pyproject.toml's override for them gives. Their folders are no
# packages (pytest imports them with importlib): --explicit-package-bases names each module by its
# path (services.vlm.tests.conftest), so the conftest.py files do not collide.
typecheck: setup
	$(VENV)/bin/mypy -p shared $(foreach s,$(wildcard services/*),-p $(notdir $(s)))
	$(VENV)/bin/mypy bench
	$(VENV)/bin/mypy --explicit-package-bases conftest.py tests $(wildcard services/*/tests)

unit: setup
	$(VENV)/bin/pytest -m "not e2e"

e2e: setup browser
	$(VENV)/bin/pytest -m e2e

# The chat-page test drives Debian's Chromium; as root we install it, otherwise that test skips.
browser:
	@command -v chromium >/dev/null || { [ "$$(id -u)" = 0 ] \
	  && (apt-get update -q && DEBIAN_FRONTEND=noninteractive apt-get install -y -q chromium) >/dev/null \
	  || echo "chromium is not installed: the chat-page test will be skipped"; }

# The real router and bridge are built (once, into the cache) so their tests always run.
# Two pytest workers, a test file each at a time (a file's stack fixture is started once): most
# tests wait on processes, not on the CPU. `make test PYTEST_JOBS=0` runs them one by one.
PYTEST_JOBS ?= 2
test: lint typecheck browser compose-check zenohd bridge containers
	$(VENV)/bin/pytest $(if $(filter-out 0,$(PYTEST_JOBS)),-n $(PYTEST_JOBS) --dist loadfile)

# The fuzzers with a larger budget than make test's few seconds: LANGNAV_FUZZ_EXAMPLES examples
# per property and per REST operation (the gateway's schemathesis and websocket fuzzers, and
# tests/fuzz's parser properties). `make fuzz FUZZ_EXAMPLES=5000` for a longer run.
FUZZ_EXAMPLES ?= 500
fuzz: setup
	LANGNAV_FUZZ_EXAMPLES=$(FUZZ_EXAMPLES) nice -n 10 $(VENV)/bin/pytest -p no:cacheprovider \
	  services/gateway/tests/test_gateway_fuzz.py $(wildcard tests/fuzz)

# The paper's three experiments on the simulator, both grounding methods: writes docs/results.md.
eval: setup
	$(VENV)/bin/python -m evaluator.suite

# Every benchmark script prints its figures (they are not asserted by the tests); the whole
# output, with the machine it ran on, also goes to docs/benchmarks.txt.
bench: setup
	@set -eo pipefail; { echo "make bench: $$(date -u '+%F %H:%M UTC'), $$(nproc) CPUs," \
	  "load average $$(cut -d' ' -f1-3 /proc/loadavg)"; \
	  for b in bench/[!_]*.py; do echo "== $$b"; $(VENV)/bin/python $$b 2>&1; done; } \
	  | tee docs/benchmarks.txt

clean:
	rm -rf $(VENV) $(TOOLS) .mypy_cache .pytest_cache .ruff_cache

# --- edge box (compose.yaml, deploy/) ---

$(LANGNAV_COMPOSE_CLI):
	@mkdir -p $(@D)
	@echo "building the Docker Compose CLI $(COMPOSE_VERSION) from the Go module proxy (once, 1.5-3 min)"
	dir=$$(GOFLAGS=-mod=mod go mod download -json github.com/docker/compose/v5@$(COMPOSE_VERSION) \
		| sed -n 's/^\t"Dir": "\(.*\)",$$/\1/p') && test -d "$$dir" && cd "$$dir" && \
	GOFLAGS="-mod=mod -buildvcs=false" CGO_ENABLED=0 nice -n 19 go build -p 2 -trimpath \
		-ldflags "-w -X github.com/docker/compose/v5/internal.Version=$(COMPOSE_VERSION)" \
		-o "$@.partial" ./cmd
	mv "$@.partial" "$@"

compose-cli: $(LANGNAV_COMPOSE_CLI)

# The real Compose CLI resolves compose.yaml for each profile (no Docker engine needed), with
# .env.example and test values for the secrets; tests/deploy checks what it resolved.
compose-check: $(LANGNAV_COMPOSE_CLI)
	@set -e; for profile in "" sim robot robot-sim; do \
	  LANGNAV_GATEWAY_API_KEY=check LANGNAV_VLM_API_KEY=check \
	    "$(LANGNAV_COMPOSE_CLI)" --env-file .env.example $${profile:+--profile $$profile} \
	    config --quiet; \
	  echo "compose.yaml is valid (profile: $${profile:-none})"; \
	done

# On an edge box with Docker: `make up PROFILE=robot`, `make logs [SERVICE=coordinator]`,
# `make down`; PROFILE=robot-sim puts the simulator on DDS behind the robot profile's bridge.
# Settings come from .env (copy .env.example first). `docker compose` if the engine's CLI has
# it, else the Compose CLI built above (the same program, standalone).
PROFILE ?= sim
DOCKER_COMPOSE ?= $(if $(shell docker compose version 2>/dev/null),docker compose,$(LANGNAV_COMPOSE_CLI))

# The edge box's Zenoh credentials and access control (docs/security.md), from .env's robots:
# the router's configuration, its user dictionary, one password per identity (made once and kept;
# delete the folder to change them all) and each robot's bridge configuration. A private folder,
# never committed; the simulator's identities are only let in with PROFILE=sim or robot-sim.
ZENOH_SECRETS := deploy/zenoh/secrets
zenoh-access: setup
	@test -f .env || { echo "no .env: cp .env.example .env and set the secrets in it" >&2; exit 1; }
	$(VENV)/bin/python -m tooling.access generate --out $(ZENOH_SECRETS) --env-file .env \
	  --listen tcp/0.0.0.0:7447 --dictionary /etc/zenoh/secrets/users.txt \
	  --bridge-config deploy/bridge/bridge.json5 $(if $(filter sim robot-sim,$(PROFILE)),--simulator)

# A Docker engine: as root, Debian's docker.io is installed and dockerd started when none answers.
engine:
	@deploy/images/engine.sh

# The images of PROFILE: the bases (upstream's, or where no registry answers their local stand-ins:
# deploy/images/bases.sh), then the Python services', one at a time so the first builds the
# layers they all share and the others reuse them. docker build's cache makes a warm run quick.
BRIDGED = $(filter robot robot-sim,$(PROFILE))
BASES = python zenoh $(if $(BRIDGED),bridge)
COMPOSE_BUILD_KEYS := LANGNAV_GATEWAY_API_KEY=$${LANGNAV_GATEWAY_API_KEY:-build} \
	LANGNAV_VLM_API_KEY=$${LANGNAV_VLM_API_KEY:-build}
images: engine zenohd zenoh-rest $(if $(BRIDGED),bridge) \
	$(if $(filter $(LANGNAV_COMPOSE_CLI),$(DOCKER_COMPOSE)),$(LANGNAV_COMPOSE_CLI))
	@set -eo pipefail; bases=$$(deploy/images/bases.sh $(BASES)); \
	  env $$bases $(COMPOSE_BUILD_KEYS) nice -n 10 $(DOCKER_COMPOSE) --profile $(PROFILE) \
	    --parallel 1 build --quiet
	@docker image ls --format '{{.Repository}}:{{.Tag}} {{.Size}}' | grep '^langnav/' | sort

# `make test` runs the container e2e (tests/deploy/test_deploy_containers*.py: profiles sim and
# robot-sim) where an engine answers or can be started (root): it builds the images first
# (robot-sim's are sim's plus the bridge's); elsewhere those tests skip.
containers:
	@if deploy/images/engine.sh; then $(MAKE) --no-print-directory images PROFILE=robot-sim; \
	  else echo "no Docker engine: the container e2e test will be skipped"; fi

up: images zenoh-access
	@set -eo pipefail; bases=$$(deploy/images/bases.sh --check $(BASES)); \
	  env $$bases $(DOCKER_COMPOSE) --profile $(PROFILE) up --detach --no-build --wait \
	    --wait-timeout 300

# Stops and removes every container and network `make up` made (the engine keeps running; the
# coordinator's journal volume stays: `docker compose down -v` forgets it too).
down:
	$(DOCKER_COMPOSE) --profile sim --profile robot --profile robot-sim down --remove-orphans

logs:
	$(DOCKER_COMPOSE) --profile sim --profile robot --profile robot-sim logs --follow --tail=200 $(SERVICE)

# One cargo target directory for the three Rust builds: they share most of zenoh's crates, so
# those compile once. Measured idle: zenohd 6 min; then the REST plugin 3.4 min (131 crates left
# to compile of the 361 it builds alone); then the bridge 6.7 min (283 of 406).
CARGO_TARGET := $(LANGNAV_CACHE)/cargo-target

$(LANGNAV_ZENOHD):
	@echo "building zenohd $(ZENOH_VERSION) from crates.io (once, ~6 min)"
	nice -n 19 cargo install zenohd --locked --version $(ZENOH_VERSION) \
		--root "$(abspath $(@D)/..)" --target-dir "$(CARGO_TARGET)"

zenohd: $(LANGNAV_ZENOHD)

# zenohd's REST plugin (deploy/zenoh-plugin-rest), which the router image's healthcheck needs.
$(LANGNAV_ZENOH_REST): deploy/zenoh-plugin-rest/Cargo.toml deploy/zenoh-plugin-rest/Cargo.lock \
		deploy/zenoh-plugin-rest/src/lib.rs
	@echo "building zenohd's REST plugin $(ZENOH_VERSION) (deploy/zenoh-plugin-rest, once)"
	CARGO_TARGET_DIR="$(CARGO_TARGET)" nice -n 19 cargo build --release --locked \
		--manifest-path deploy/zenoh-plugin-rest/Cargo.toml
	install -D -m 644 "$(CARGO_TARGET)/release/liblangnav_zenoh_plugin_rest.so" "$@"

zenoh-rest: $(LANGNAV_ZENOH_REST)

# Our zenoh-bridge-ros2dds (deploy/bridge): CycloneDDS is built from source by the cyclors crate,
# with cmake and bindgen (libclang).
$(LANGNAV_BRIDGE): deploy/bridge/Cargo.toml deploy/bridge/Cargo.lock deploy/bridge/src/main.rs
	@dpkg -s libclang-dev >/dev/null 2>&1 || { apt-get update -qq && apt-get install -y -qq libclang-dev; }
	@echo "building zenoh-bridge-ros2dds $(ZENOH_VERSION) (deploy/bridge; once, ~10 min)"
	CARGO_TARGET_DIR="$(CARGO_TARGET)" nice -n 19 cargo build --release --locked \
		--manifest-path deploy/bridge/Cargo.toml
	install -D -m 755 "$(CARGO_TARGET)/release/langnav-bridge-ros2dds" "$@"

bridge: $(LANGNAV_BRIDGE)
