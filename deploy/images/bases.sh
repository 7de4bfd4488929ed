#!/bin/bash
# The images compose.yaml builds on and runs, for `make images` / `make up` and the container
# e2e test. Prints one NAME=image line per base, the variables compose reads:
#   LANGNAV_EDGE_PYTHON_IMAGE  base of the Python services   upstream python:3.11-slim-bookworm
#   LANGNAV_EDGE_ZENOH_IMAGE   the router                    upstream eclipse/zenoh:1.10.2
#   LANGNAV_EDGE_BRIDGE_IMAGE  the bridge (profile robot)    upstream eclipse/zenoh-bridge-ros2dds:1.10.2
# Each is the upstream image when the engine has it or can pull it (LANGNAV_EDGE_PULL=never:
# don't try), else its local stand-in, built here once from Debian's packages and our own
# builds (docs/deploy.md, "Images"):
#   langnav/debian:bookworm-<hash>  mmdebstrap's minbase bookworm (imported; the hash is of the
#                                   command that made it, so a change makes a new one)
#   langnav/python:3.11-bookworm    python.Dockerfile: Debian's Python 3.11, trusting the
#                                   host's local CAs (/usr/local/share/ca-certificates)
#   langnav/zenoh:1.10.2            zenoh.Dockerfile: $LANGNAV_ZENOHD and $LANGNAV_ZENOH_REST
#   langnav/zenoh-bridge-ros2dds:1.10.2   bridge.Dockerfile: $LANGNAV_BRIDGE
# docker build's cache keeps a rebuild of an unchanged stand-in to a second or two.
# Usage: bases.sh [--check] python|zenoh|bridge...  (the bases asked for; all three by default).
# With --check nothing is built or pulled: exit 3 and name what is missing.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
check=false
[ "${1:-}" = --check ] && { check=true; shift; }
[ $# -gt 0 ] || set -- python zenoh bridge
mirror=${LANGNAV_DEBIAN_MIRROR:-http://deb.debian.org/debian}
security=${LANGNAV_DEBIAN_SECURITY_MIRROR:-http://deb.debian.org/debian-security}

say() { echo "$@" >&2; }
present() { docker image inspect "$1" >/dev/null 2>&1; }
missing() { say "$1"; exit 3; }

# The upstream image if it is here or can be pulled (bounded: a registry that does not answer).
upstream() {
  present "$1" && return 0
  [ "${LANGNAV_EDGE_PULL:-auto}" = never ] && return 1
  $check && return 1
  timeout 120 docker pull -q "$1" >/dev/null 2>&1
}

debian_image() {
  set -- --variant=minbase --include=netbase \
    --hook-dir=/usr/share/mmdebstrap/hooks/merged-usr \
    --aptopt='APT::Install-Recommends "false"' \
    --dpkgopt='path-exclude=/usr/share/man/*' --dpkgopt='path-exclude=/usr/share/info/*' \
    --dpkgopt='path-exclude=/usr/share/doc/*' --dpkgopt='path-include=/usr/share/doc/*/copyright' \
    --dpkgopt='path-exclude=/usr/share/locale/*' \
    bookworm - "deb $mirror bookworm main" "deb $mirror bookworm-updates main" \
    "deb $security bookworm-security main"
  image=langnav/debian:bookworm-$(echo "$*" | sha256sum | cut -c1-12)
  if ! present "$image"; then
    $check && missing "$image is not built: make images"
    [ "$(id -u)" = 0 ] || { say "building $image needs root (mmdebstrap, apt)"; exit 1; }
    command -v mmdebstrap >/dev/null || {
      say "installing mmdebstrap"
      { apt-get update -q && DEBIAN_FRONTEND=noninteractive apt-get install -y -q mmdebstrap; } \
        >/dev/null
    }
    say "building $image (mmdebstrap, ~1-2 min)"
    log=$(mktemp)
    if ! nice -n 10 mmdebstrap --quiet "$@" 2>"$log" \
      | docker import --change 'ENV LANG=C.UTF-8' --change 'CMD ["bash"]' - "$image" >/dev/null
    then
      tail -n 30 "$log" >&2
      rm -f "$log"
      exit 1
    fi
    rm -f "$log"
  fi
  echo "$image"
}

# build IMAGE DOCKERFILE PATH[=NAME]...: a stand-in from a context of the given files.
build() {
  local image=$1 dockerfile=$2 context debian file src dest
  shift 2
  if $check; then
    present "$image" && return 0
    missing "$image is not built: make images"
  fi
  debian=$(debian_image)
  context=$(mktemp -d)
  trap 'rm -rf "$context" "$context.log"' EXIT
  for file in "$@"; do
    src=${file%%=*} dest=${file#*=}
    [ -f "$src" ] || { say "$src is missing (the Makefile's zenohd, zenoh-rest, bridge)"; exit 1; }
    cp "$src" "$context/$dest"
  done
  mkdir "$context/ca-certificates"
  find /usr/local/share/ca-certificates -maxdepth 1 -name '*.crt' -exec cp {} "$context/ca-certificates/" \; \
    2>/dev/null || true
  say "building $image"
  if ! nice -n 10 docker build -f "$here/$dockerfile" --build-arg DEBIAN_IMAGE="$debian" \
    -t "$image" "$context" >"$context.log" 2>&1; then
    tail -n 30 "$context.log" >&2
    rm -f "$context.log"
    exit 1
  fi
  rm -rf "$context" "$context.log"
  trap - EXIT
}

for base in "$@"; do
  case $base in
    python)
      name=LANGNAV_EDGE_PYTHON_IMAGE image=python:3.11-slim-bookworm
      standin=langnav/python:3.11-bookworm
      set -- python.Dockerfile ;;
    zenoh)
      name=LANGNAV_EDGE_ZENOH_IMAGE image=eclipse/zenoh:1.10.2 standin=langnav/zenoh:1.10.2
      set -- zenoh.Dockerfile "${LANGNAV_ZENOHD:-\$LANGNAV_ZENOHD}=zenohd" \
        "${LANGNAV_ZENOH_REST:-\$LANGNAV_ZENOH_REST}=libzenoh_plugin_rest.so" ;;
    bridge)
      name=LANGNAV_EDGE_BRIDGE_IMAGE image=eclipse/zenoh-bridge-ros2dds:1.10.2
      standin=langnav/zenoh-bridge-ros2dds:1.10.2
      set -- bridge.Dockerfile "${LANGNAV_BRIDGE:-\$LANGNAV_BRIDGE}=zenoh-bridge-ros2dds" ;;
    *) say "unknown base $base (python, zenoh or bridge)"; exit 2 ;;
  esac
  if ! upstream "$image"; then
    image=$standin
    build "$image" "$@"
  fi
  echo "$name=$image"
done
