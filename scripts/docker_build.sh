#!/usr/bin/env bash
# Builds the handlift-server container image without a Docker engine or an
# image registry: the Debian 12 base image comes from debootstrap + podman
# import, the image itself from buildah (chroot isolation). Idempotent: an
# existing base image is reused (delete it, or pass --rebuild-base, to redo).
# Usage: bash scripts/docker_build.sh [--rebuild-base] [--no-cache] [--stage=NAME]
#   --stage=NAME  build only up to that Dockerfile stage (deps, build,
#                 runtime-base), e.g. to warm the layer cache
# Environment: HANDLIFT_IMAGE (default localhost/handlift-server:latest),
#              HANDLIFT_BASE_IMAGE (default localhost/debian:bookworm),
#              HANDLIFT_DEBIAN_MIRROR (default http://deb.debian.org/debian),
#              HANDLIFT_JOBS (parallel compile jobs in the build stage, default 2).
# Needs root and the Debian packages podman, buildah, debootstrap (installed
# here if missing). Takes long (a fresh gRPC build stage): run it in the
# background. scripts/docker_run.sh starts and checks the result.
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
image=${HANDLIFT_IMAGE:-localhost/handlift-server:latest}
base=${HANDLIFT_BASE_IMAGE:-localhost/debian:bookworm}
mirror=${HANDLIFT_DEBIAN_MIRROR:-http://deb.debian.org/debian}
jobs=${HANDLIFT_JOBS:-2}
rebuild_base=0
stage=""
bud_args=()
for arg in "$@"; do
  case "$arg" in
    --rebuild-base) rebuild_base=1 ;;
    --no-cache) bud_args+=(--no-cache) ;;
    --stage=*) stage=${arg#--stage=} ;;
    *) echo "docker_build.sh: unknown argument '$arg'" >&2; exit 2 ;;
  esac
done
t0=$SECONDS
phase() { echo "== docker_build.sh: $1 (at $((SECONDS - t0)) s)"; }

need=()
for p in podman buildah debootstrap runc; do
  command -v "$p" >/dev/null || need+=("$p")
done
if ((${#need[@]})); then
  phase "installing ${need[*]}"
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq
  apt-get install -y -qq --no-install-recommends "${need[@]}"
fi

# 1. The base image: no registry is reachable, so make Debian 12 ourselves.
if ((rebuild_base)) || ! podman image exists "$base"; then
  phase "debootstrap bookworm -> $base"
  rootfs=$(mktemp -d /var/tmp/handlift-rootfs.XXXXXX)
  trap 'rm -rf "$rootfs"' EXIT
  debootstrap --variant=minbase bookworm "$rootfs" "$mirror" >/dev/null
  # Same sources as a stock debian:bookworm image (security updates too).
  cat >"$rootfs/etc/apt/sources.list" <<SOURCES
deb $mirror bookworm main
deb $mirror bookworm-updates main
deb http://deb.debian.org/debian-security bookworm-security main
SOURCES
  rm -rf "$rootfs"/var/cache/apt/archives/*.deb "$rootfs"/var/lib/apt/lists/*
  tar -C "$rootfs" --numeric-owner -c . |
    podman import --change 'CMD ["/bin/bash"]' - "$base" >/dev/null
  rm -rf "$rootfs"
  trap - EXIT
fi
podman image exists "$base"
phase "base image $base ready"

# 2. The image: build stage (Debian -dev packages, cmake) and runtime stage.
# Docker format, not OCI: OCI images cannot carry a HEALTHCHECK.
if [ -n "$stage" ]; then
  bud_args+=(--target "$stage")
  image="localhost/handlift-stage-$stage:latest"
fi
phase "buildah bud -> $image"
buildah bud --isolation chroot --layers --format docker "${bud_args[@]}" \
  --build-arg BASE_IMAGE="$base" --build-arg JOBS="$jobs" \
  --ignorefile "$root/docker/dockerignore" \
  -f "$root/docker/Dockerfile" -t "$image" "$root"
phase "built $image ($(podman image inspect --format '{{.Size}}' "$image") bytes)"
