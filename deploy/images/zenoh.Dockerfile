# The local stand-in for eclipse/zenoh:1.10.2 (bases.sh), from our zenohd build and its REST
# plugin, with upstream's contract: /zenohd behind /entrypoint.sh (every argument passed on),
# plugins next to it (zenohd looks beside its executable), RUST_LOG=info, the same ports, and
# busybox's wget, which the router's healthcheck uses. Context: zenohd, libzenoh_plugin_rest.so.
ARG DEBIAN_IMAGE
FROM ${DEBIAN_IMAGE}
RUN apt-get update -q \
 && DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends busybox \
 && ln -s /bin/busybox /usr/local/bin/wget \
 && rm -rf /var/lib/apt/lists/* /var/cache/apt/*.bin /var/log/apt /var/log/dpkg.log
COPY zenohd libzenoh_plugin_rest.so /
RUN printf '#!/bin/sh\necho " * Starting: /zenohd $*"\nexec /zenohd "$@"\n' > /entrypoint.sh \
 && chmod 755 /entrypoint.sh
EXPOSE 7447/udp 7447/tcp 8000/tcp
ENV RUST_LOG=info
ENTRYPOINT ["/entrypoint.sh"]
