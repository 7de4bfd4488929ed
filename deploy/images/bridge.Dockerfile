# The local stand-in for eclipse/zenoh-bridge-ros2dds:1.10.2 (bases.sh), from our bridge build
# (deploy/bridge), with upstream's contract: /zenoh-bridge-ros2dds behind /entrypoint.sh (every
# argument passed on), RUST_LOG=info, and busybox's wget for the healthcheck. Context: the
# bridge binary as zenoh-bridge-ros2dds.
ARG DEBIAN_IMAGE
FROM ${DEBIAN_IMAGE}
RUN apt-get update -q \
 && DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends busybox \
 && ln -s /bin/busybox /usr/local/bin/wget \
 && rm -rf /var/lib/apt/lists/* /var/cache/apt/*.bin /var/log/apt /var/log/dpkg.log
COPY zenoh-bridge-ros2dds /
RUN printf '#!/bin/sh\necho " * Starting: /zenoh-bridge-ros2dds $*"\nexec /zenoh-bridge-ros2dds "$@"\n' \
      > /entrypoint.sh \
 && chmod 755 /entrypoint.sh
EXPOSE 7447/tcp 8000/tcp
ENV RUST_LOG=info
ENTRYPOINT ["/entrypoint.sh"]
