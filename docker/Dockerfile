# handlift-server container image: multi-stage, Debian 12.
#
#   deps          Debian -dev packages (a cached layer)
#   build         compiles handlift-server and handlift-client into /opt/handlift/bin
#   runtime-base  only the runtime shared libraries and a non-root user
#   (final)       runtime-base + /opt/handlift, health check by handlift-client
#
# Built by scripts/docker_build.sh (buildah, chroot isolation, base image from
# debootstrap: no registry needed); `docker build -f docker/Dockerfile .` from
# the repository root works as well where a Docker engine exists. The build
# context is the repository root; docker/dockerignore keeps build trees out.
ARG BASE_IMAGE=docker.io/library/debian:bookworm

FROM ${BASE_IMAGE} AS deps
RUN apt-get update \
 && DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends \
      build-essential cmake ninja-build pkg-config ca-certificates \
      libeigen3-dev libabsl-dev \
      libgrpc++-dev protobuf-compiler protobuf-compiler-grpc libprotobuf-dev \
      libsqlite3-dev prometheus-cpp-dev nlohmann-json3-dev \
      libceres-dev \
 && rm -rf /var/lib/apt/lists/*

FROM deps AS build
ARG JOBS=2
WORKDIR /src
COPY CMakeLists.txt ./
COPY cmake/ cmake/
COPY proto/ proto/
COPY core/ core/
COPY io/ io/
COPY tools/ tools/
COPY server/ server/
COPY client/ client/
# Only the service's two binaries: no tests, benchmarks or CLI (the CLI's
# Ceres baseline is configured, hence libceres-dev above, but not built, so
# the runtime needs no Ceres).
RUN cmake -S . -B /build -G Ninja -DCMAKE_BUILD_TYPE=Release \
      -DHANDLIFT_BUILD_TESTS=OFF -DHANDLIFT_BUILD_BENCH=OFF -DHANDLIFT_BUILD_SERVICE=ON \
 && cmake --build /build -j "${JOBS}" --target handlift-server handlift-client \
 && install -D -s -m 0755 /build/server/handlift-server /opt/handlift/bin/handlift-server \
 && install -D -s -m 0755 /build/client/handlift-client /opt/handlift/bin/handlift-client

FROM ${BASE_IMAGE} AS runtime-base
# The shared libraries the binaries link (ldd), nothing else: no compiler,
# no headers, no package lists.
RUN apt-get update \
 && DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends \
      libgrpc++1.51 libgrpc29 libprotobuf32 libabsl20220623 libsqlite3-0 \
      libprometheus-cpp-core1.0 libprometheus-cpp-pull1.0 ca-certificates \
 && rm -rf /var/lib/apt/lists/* \
 && useradd --system --uid 10001 --user-group --home-dir /var/lib/handlift \
      --shell /usr/sbin/nologin handlift \
 && install -d -o handlift -g handlift -m 0750 /var/lib/handlift

FROM runtime-base
COPY --from=build /opt/handlift /opt/handlift
# Fail the build, not the first start, if a runtime library is missing.
RUN ! ldd /opt/handlift/bin/* | grep -F "not found"
ENV PATH=/opt/handlift/bin:$PATH \
    HANDLIFT_LISTEN=0.0.0.0:50051 \
    HANDLIFT_METRICS_LISTEN=0.0.0.0:9464 \
    HANDLIFT_STORE=sqlite:/var/lib/handlift/profiles.sqlite \
    HANDLIFT_DRAIN_TIMEOUT=10s \
    HANDLIFT_HEALTH_TARGET=127.0.0.1:50051
USER handlift:handlift
WORKDIR /var/lib/handlift
# The profile store (SQLite, WAL): keep it on a volume.
VOLUME ["/var/lib/handlift"]
EXPOSE 50051 9464
# grpc.health.v1 Check through the project's own client: exit 0 iff SERVING.
# Set HANDLIFT_HEALTH_TARGET when HANDLIFT_LISTEN moves the port.
HEALTHCHECK --interval=10s --timeout=3s --start-period=5s --retries=3 \
  CMD handlift-client --health --target "$HANDLIFT_HEALTH_TARGET" --timeout-ms 2000
# SIGTERM drains gracefully within HANDLIFT_DRAIN_TIMEOUT.
STOPSIGNAL SIGTERM
ENTRYPOINT ["handlift-server"]
