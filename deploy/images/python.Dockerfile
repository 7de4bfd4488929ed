# The local stand-in for python:3.11-slim-bookworm (bases.sh), where no registry is reachable:
# Debian bookworm with its own Python 3.11 (`python3`, `python`, venv with pip, CA certificates),
# what deploy/Dockerfile needs of its base. It trusts the host's own local CAs
# (/usr/local/share/ca-certificates, e.g. a TLS-intercepting proxy's), as the host does: the
# image builds download from PyPI through the host's network.
ARG DEBIAN_IMAGE
FROM ${DEBIAN_IMAGE}
COPY ca-certificates/ /usr/local/share/ca-certificates/
RUN apt-get update -q \
 && DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends \
      python3 python3-venv python-is-python3 ca-certificates \
 && rm -rf /var/lib/apt/lists/* /var/cache/apt/*.bin /var/log/apt /var/log/dpkg.log
CMD ["python3"]
