#!/usr/bin/env bash
# Installs, builds and runs the whole test suite twice: the Release build in
# build/ and an AddressSanitizer + UndefinedBehaviorSanitizer build in
# build-asan/. Exits non-zero if anything fails. Run as root on Debian 12.
# Usage: bash scripts/test.sh
# Environment: HANDLIFT_JOBS (default nproc), HANDLIFT_BUILD_DIR (default
#              <repo>/build), HANDLIFT_ASAN_BUILD_DIR (default <repo>/build-asan),
#              HANDLIFT_SKIP_ASAN=1 skips the sanitizer pass (quick local runs;
#              CI runs both).
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
jobs=${HANDLIFT_JOBS:-$(nproc)}
build=${HANDLIFT_BUILD_DIR:-$root/build}
asan=${HANDLIFT_ASAN_BUILD_DIR:-$root/build-asan}
export HANDLIFT_BUILD_DIR=$build
t0=$SECONDS
phase() { echo "== test.sh: $1 (at $((SECONDS - t0)) s)"; }

phase "setup + Release build"
bash "$root/scripts/setup.sh"
phase "Release tests"
ctest --test-dir "$build" --output-on-failure -j "$jobs"

if [ "${HANDLIFT_SKIP_ASAN:-0}" != 1 ]; then
  phase "ASan+UBSan build"
  # The whole suite, bench/ smoke tests included, without the measuring
  # programs no test runs. -O1 keeps the sanitizer build and run fast enough;
  # asserts stay on (no NDEBUG).
  cmake -S "$root" -B "$asan" -G Ninja -DCMAKE_BUILD_TYPE=Release \
    -DCMAKE_CXX_FLAGS_RELEASE=-O1 -DHANDLIFT_SANITIZE=ON \
    -DHANDLIFT_BUILD_MEASUREMENT_PROGRAMS=OFF >/dev/null
  cmake --build "$asan" -j "$jobs"
  phase "ASan+UBSan tests"
  # Tests that assert real-time behaviour (no frame dropped at 60 Hz) run in
  # the Release pass only: under the sanitizers every call is several times
  # slower, so such an assertion would measure the instrumentation.
  realtime_only='ClientToolTest\.OutputEqualsHandliftLiftSequenceInLockStepAndAt60Hz'

  ASAN_OPTIONS=${ASAN_OPTIONS:-detect_leaks=1:abort_on_error=1:strict_string_checks=1} \
  UBSAN_OPTIONS=${UBSAN_OPTIONS:-print_stacktrace=1:halt_on_error=1} \
    ctest --test-dir "$asan" --output-on-failure -j "$jobs" -E "$realtime_only"
fi
phase "all tests passed"
