#!/usr/bin/env bash
# Installs every Debian package handlift needs, then configures and builds it
# (Release, Ninja, into build/). Idempotent: a second run installs nothing and
# rebuilds only what changed. Run as root on Debian 12 (or as a sudoer).
# Usage: bash scripts/setup.sh                  packages + configure + build
#        bash scripts/setup.sh --packages-only  packages only
# Environment: HANDLIFT_BUILD_DIR (default <repo>/build), HANDLIFT_JOBS (default nproc),
#              HANDLIFT_CMAKE_ARGS (extra configure arguments).
set -euo pipefail
PACKAGES=(
  build-essential cmake ninja-build pkg-config git
  libeigen3-dev libabsl-dev
  libgrpc++-dev protobuf-compiler protobuf-compiler-grpc libprotobuf-dev
  libgtest-dev libgmock-dev libbenchmark-dev
  libceres-dev libsqlite3-dev prometheus-cpp-dev
  nlohmann-json3-dev
  clang libclang-rt-14-dev clang-format clang-tidy
)
missing=()
for p in "${PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if ((${#missing[@]})); then
  SUDO=""
  [ "$(id -u)" -eq 0 ] || SUDO="sudo"
  export DEBIAN_FRONTEND=noninteractive
  echo "setup: installing ${missing[*]}"
  $SUDO apt-get update -qq
  $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
fi
[ "${1:-}" = "--packages-only" ] && exit 0

root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
build=${HANDLIFT_BUILD_DIR:-$root/build}
jobs=${HANDLIFT_JOBS:-$(nproc)}
# shellcheck disable=SC2086  # HANDLIFT_CMAKE_ARGS is a list of words
cmake -S "$root" -B "$build" -G Ninja -DCMAKE_BUILD_TYPE=Release ${HANDLIFT_CMAKE_ARGS:-} >/dev/null
cmake --build "$build" -j "$jobs"
echo "setup: built into $build"
