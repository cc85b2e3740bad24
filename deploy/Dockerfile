# syntax=docker/dockerfile:1
# The cosafe image: every binary, built from Debian 12 packages only.
#
#   docker build -f deploy/Dockerfile -t cosafe:latest .     (or docker compose build)
#
# Stage 1 installs the build dependencies with tools/setup.sh (the same
# package list as a development machine) and builds the release preset
# without -march=native, so the image runs on any x86-64 host. Stage 2 is a
# slim Debian with only the shared libraries the binaries link (found with
# ldd + dpkg -S in stage 1), the binaries in /usr/local/bin and the DDS
# profiles in /etc/cosafe/dds (docker-compose.yml mounts deploy/dds over it
# read-only). Services run as the unprivileged user `cosafe`; the metrics
# database lives in /var/lib/cosafe (a volume).

FROM debian:12 AS build
ENV DEBIAN_FRONTEND=noninteractive
COPY tools/setup.sh /src/tools/setup.sh
RUN /src/tools/setup.sh && rm -rf /var/lib/apt/lists/*
COPY . /src
WORKDIR /src
RUN rm -rf build \
 && cmake --preset release -DCOSAFE_NATIVE=OFF -DCOSAFE_CCACHE=OFF -DBUILD_TESTING=OFF -DCOSAFE_BUILD_BENCH=OFF \
 && cmake --build build/release -j"$(nproc)" \
 && mkdir -p /opt/cosafe/bin \
 && find build/release -type f -perm -u+x -name 'cosafe*' ! -name '*.so*' ! -path '*/CMakeFiles/*' \
      -exec cp {} /opt/cosafe/bin/ \; \
 && for f in /opt/cosafe/bin/*; do ldd "$f"; done \
      | awk '$2 == "=>" && $3 ~ /^\// {print $3}' | sort -u \
      | while read -r lib; do \
          dpkg -S "$lib" 2>/dev/null || dpkg -S "$(readlink -f "$lib")" 2>/dev/null \
            || dpkg -S "/usr$lib" 2>/dev/null || true; \
        done \
      | cut -d: -f1 | sort -u > /opt/cosafe/runtime-packages.txt \
 && test -s /opt/cosafe/runtime-packages.txt \
 && ls /opt/cosafe/bin/cosafe-health /opt/cosafe/bin/cosafe-metrics-store /opt/cosafe/bin/cosafe-learner

FROM debian:12-slim AS runtime
ENV DEBIAN_FRONTEND=noninteractive
COPY --from=build /opt/cosafe/runtime-packages.txt /tmp/runtime-packages.txt
RUN apt-get update -qq \
 && xargs -a /tmp/runtime-packages.txt apt-get install -y -qq --no-install-recommends \
 && rm -rf /var/lib/apt/lists/* /tmp/runtime-packages.txt \
 && useradd --system --home-dir /var/lib/cosafe --create-home cosafe
COPY --from=build /opt/cosafe/bin/ /usr/local/bin/
COPY deploy/dds/ /etc/cosafe/dds/
COPY examples/ /usr/share/cosafe/examples/
USER cosafe
WORKDIR /var/lib/cosafe
VOLUME ["/var/lib/cosafe"]
# gRPC: learner 50051, metrics store 50052, env-sim 50061, policy server
# 50062, safety filter 50063 (DDS uses UDP 7400+ on the compose network).
EXPOSE 50051 50052 50061 50062 50063
HEALTHCHECK NONE
CMD ["cosafe-metrics-store", "--listen", "0.0.0.0:50052", "--insecure", "--db", "/var/lib/cosafe/cosafe.db"]
