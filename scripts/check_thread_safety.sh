#!/usr/bin/env bash
# Compiles the libraries (and the tests' server helpers) with clang's
# -Wthread-safety, as errors: abseil's lock annotations (ABSL_GUARDED_BY,
# ABSL_EXCLUSIVE_LOCKS_REQUIRED, ...) are checked only by clang, and g++
# ignores them. The code's own -Wall -Wextra -Werror come with it, so this is
# also a second compiler's warnings. Not part of scripts/test.sh: it adds
# minutes to a suite that is at its 15-minute goal's edge.
# Usage: bash scripts/check_thread_safety.sh   (packages: scripts/setup.sh --packages-only)
# Environment: HANDLIFT_TSA_BUILD_DIR (default <repo>/build-tsa), HANDLIFT_JOBS (default nproc).
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
dir=${HANDLIFT_TSA_BUILD_DIR:-$root/build-tsa}
jobs=${HANDLIFT_JOBS:-$(nproc)}
# -O0: only the diagnostics are wanted, and they do not depend on it.
CC=clang CXX=clang++ cmake -S "$root" -B "$dir" -G Ninja -DCMAKE_BUILD_TYPE=Debug \
  -DCMAKE_CXX_FLAGS_DEBUG=-O0 -DCMAKE_CXX_FLAGS=-Wthread-safety \
  -DHANDLIFT_BUILD_MEASUREMENT_PROGRAMS=OFF >/dev/null
targets=(handlift_core handlift_io handlift_server_lib handlift_client handlift_loadgen_lib
         handlift_server_test_util)
cmake --build "$dir" -j "$jobs" --target "${targets[@]}"
echo "check_thread_safety: no warning in ${targets[*]}"
