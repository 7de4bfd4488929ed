# One image pattern for every langnav Python service (compose.yaml builds each with it):
#   docker build -f deploy/Dockerfile --build-arg SERVICE=coordinator -t langnav/coordinator .
# SERVICE is the package under services/ (gateway, coordinator, vlm, grounding, navigator,
# sim_robot); PYTHON_IMAGE the base, python:3.11-slim-bookworm or its local stand-in
# (deploy/images/bases.sh). The images share their lower layers: the base, the service user and
# the third-party packages of langnav-shared (numpy, zenoh, pydantic, rosbags: about 100 MB),
# which every service needs; each image adds only its own packages on top, exactly as locked in
# uv.lock, without dev tools. Works with the classic builder (Compose without buildx) and
# BuildKit alike: no BuildKit-only instructions.
ARG PYTHON_IMAGE=python:3.11-slim-bookworm

# The workspace manifests only, so the dependency layers below are rebuilt when a pyproject.toml
# or uv.lock changes, not on every source edit (COPY --from checks the copied files' contents).
FROM ${PYTHON_IMAGE} AS manifests
WORKDIR /src
COPY . .
RUN mkdir /manifests \
 && find . \( -name pyproject.toml -o -name uv.lock \) -exec cp --parents {} /manifests/ \;

# uv, and the venv of langnav-shared's third-party packages: the layer every service shares.
FROM ${PYTHON_IMAGE} AS common
# pip and uv trust the base's CA store (the local base adds the host's own CAs to it).
ENV UV_PYTHON_DOWNLOADS=never UV_PYTHON_PREFERENCE=only-system UV_COMPILE_BYTECODE=1 \
    UV_LINK_MODE=copy UV_NO_CACHE=1 UV_PROJECT_ENVIRONMENT=/app/.venv PATH=/opt/uv/bin:$PATH \
    UV_SYSTEM_CERTS=1 PIP_CERT=/etc/ssl/certs/ca-certificates.crt
# In a venv of its own: Debian's Python (the local base) refuses pip installs into the system.
RUN python3 -m venv /opt/uv \
 && /opt/uv/bin/pip install --no-cache-dir --disable-pip-version-check uv==0.13.8
WORKDIR /src
COPY --from=manifests /manifests/ ./
RUN uv sync --locked --no-dev --no-install-workspace --package langnav-shared \
 && cd /app/.venv && find . \( -type f -o -type l \) -exec sha1sum {} + | sort > /common.sha1

FROM common AS build
ARG SERVICE
RUN test -n "$SERVICE" || { echo "build arg SERVICE is required" >&2; exit 1; }
RUN uv sync --locked --no-dev --no-install-workspace --package "langnav-$(echo "$SERVICE" | tr _ -)"
# Only its own sources (and shared's): an edit elsewhere leaves this image's build cached.
COPY shared shared
COPY services/${SERVICE} services/${SERVICE}
RUN uv sync --locked --no-dev --no-editable --package "langnav-$(echo "$SERVICE" | tr _ -)" \
 && ln -s "langnav-$(echo "$SERVICE" | tr _ -)" /app/.venv/bin/langnav-service \
 && /app/.venv/bin/python -c "import ${SERVICE}.__main__, shared.health"
# What the service adds to the common venv (new or changed files) becomes its own layer. The
# common layer stays as it is below it, so a file the service's sync removed would linger:
# refuse that instead.
RUN cd /app/.venv && find . \( -type f -o -type l \) -exec sha1sum {} + | sort > /service.sha1 \
 && cut -c43- /common.sha1 | sort > /common.paths && cut -c43- /service.sha1 | sort > /service.paths \
 && removed=$(comm -23 /common.paths /service.paths) \
 && if [ -n "$removed" ]; then echo "the service's sync removed common files: $removed" >&2; exit 1; fi \
 && comm -13 /common.sha1 /service.sha1 | cut -c43- > /delta.list \
 && mkdir -p /delta/app/.venv && tar -C /app/.venv -cf - -T /delta.list | tar -C /delta/app/.venv -xf -

# What every service's image has: the base, the service user and the common venv.
FROM ${PYTHON_IMAGE} AS runtime-common
# The one directory a service writes is /var/lib/langnav (the coordinator's journal, on a volume
# mounted there: a new named volume takes this directory's owner).
RUN useradd --system --uid 10001 --user-group --no-create-home --shell /usr/sbin/nologin langnav \
 && install -d -o 10001 -g 10001 /var/lib/langnav
# Root-owned and read-only for the service: it writes nothing else but its logs (stdout).
COPY --from=common /app/.venv /app/.venv
# Two malloc arenas: with one per thread (glibc's default, up to 8 per core) the per-request
# threads grew the coordinator from 107 to 149 MiB under load in bench/memory.py; 134 with two.
ENV PATH=/app/.venv/bin:$PATH PYTHONUNBUFFERED=1 PYTHONDONTWRITEBYTECODE=1 MALLOC_ARENA_MAX=2

FROM runtime-common AS runtime
ARG SERVICE
LABEL org.opencontainers.image.title="langnav-${SERVICE}"
COPY --from=build /delta/ /
USER 10001:10001
CMD ["langnav-service"]
