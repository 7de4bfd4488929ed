#!/bin/sh
# Make sure a Docker engine answers (make up, make test). As root on Debian: install docker.io
# when dockerd is missing and start dockerd when nothing answers (no systemd needed); elsewhere
# say what is missing. Exit 0 when the engine answers, 1 when it does not.
set -u
log=${LANGNAV_DOCKERD_LOG:-/var/log/langnav-dockerd.log}

answers() { docker info >/dev/null 2>&1; }

if ! command -v docker >/dev/null 2>&1 || ! answers; then
  if [ "$(id -u)" != 0 ]; then
    echo "no Docker engine answers and this is not root: start one (or run as root)" >&2
    exit 1
  fi
  if ! command -v dockerd >/dev/null 2>&1; then
    echo "installing Debian's docker.io (~25 s)"
    { apt-get update -q && DEBIAN_FRONTEND=noninteractive apt-get install -y -q docker.io; } \
      >/dev/null || { echo "apt-get install docker.io failed" >&2; exit 1; }
  fi
  if ! answers; then
    echo "starting dockerd (log: $log)"
    # Detached from make's session: the engine outlives this command, as a system service would.
    setsid dockerd >>"$log" 2>&1 </dev/null &
    tries=0
    until answers; do
      tries=$((tries + 1))
      if [ "$tries" -gt 60 ]; then
        echo "dockerd did not answer within 30 s; its log, $log, ends with:" >&2
        tail -n 20 "$log" >&2
        exit 1
      fi
      sleep 0.5
    done
  fi
fi
