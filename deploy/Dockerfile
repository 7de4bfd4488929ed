# syntax=docker/dockerfile:1
# One image pattern for every langnav Python service (compose.yaml builds each with it):
#   docker build -f deploy/Dockerfile --build-arg SERVICE=coordinator -t langnav/coordinator .
# SERVICE is the package under services/ (gateway, coordinator, vlm, grounding, navigator,
# sim_robot). The build stage installs exactly that package's locked dependencies (uv.lock) and
# the package itself, without dev tools, into /app/.venv; the runtime stage copies that venv
# alone and runs the package's console script as an unprivileged user.
ARG PYTHON_IMAGE=python:3.11-slim-bookworm

# The workspace manifests only, so the dependency layer below is rebuilt when a pyproject.toml
# or uv.lock changes, not on every source edit (COPY --from checks the copied files' contents).
FROM ${PYTHON_IMAGE} AS manifests
WORKDIR /src
COPY . .
RUN mkdir /manifests \
 && find . \( -name pyproject.toml -o -name uv.lock \) -exec cp --parents {} /manifests/ \;

FROM ${PYTHON_IMAGE} AS build
ARG SERVICE
ENV UV_PYTHON_DOWNLOADS=never UV_PYTHON_PREFERENCE=only-system UV_COMPILE_BYTECODE=1 \
    UV_LINK_MODE=copy UV_PROJECT_ENVIRONMENT=/app/.venv
RUN test -n "$SERVICE" || { echo "build arg SERVICE is required" >&2; exit 1; }
RUN pip install --no-cache-dir uv==0.13.8
WORKDIR /src
COPY --from=manifests /manifests/ ./
RUN --mount=type=cache,target=/root/.cache/uv \
    uv sync --locked --no-dev --no-install-workspace --package "langnav-$(echo "$SERVICE" | tr _ -)"
COPY shared shared
COPY services services
RUN --mount=type=cache,target=/root/.cache/uv \
    uv sync --locked --no-dev --no-editable --package "langnav-$(echo "$SERVICE" | tr _ -)" \
 && ln -s "langnav-$(echo "$SERVICE" | tr _ -)" /app/.venv/bin/langnav-service \
 && /app/.venv/bin/python -c "import ${SERVICE}.__main__, shared.health"

FROM ${PYTHON_IMAGE} AS runtime
ARG SERVICE
LABEL org.opencontainers.image.title="langnav-${SERVICE}"
RUN useradd --system --uid 10001 --user-group --no-create-home --shell /usr/sbin/nologin langnav
# The one directory a service writes (the coordinator's journal, on a volume mounted there: a
# new named volume takes this directory's owner).
RUN install -d -o 10001 -g 10001 /var/lib/langnav
# Root-owned and read-only for the service: it writes nothing else but its logs (stdout).
COPY --from=build /app/.venv /app/.venv
# Two malloc arenas: with one per thread (glibc's default, up to 8 per core) the per-request
# threads grew the coordinator from 107 to 149 MiB under load in bench/memory.py; 134 with two.
ENV PATH=/app/.venv/bin:$PATH PYTHONUNBUFFERED=1 PYTHONDONTWRITEBYTECODE=1 MALLOC_ARENA_MAX=2
USER 10001:10001
CMD ["langnav-service"]
