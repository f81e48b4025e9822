#!/usr/bin/env bash
# Runs the image built by scripts/docker_build.sh and checks it end to end:
#  1. starts handlift-server (podman, runc, host network, listening on
#     127.0.0.1 only) with a named volume for the SQLite profile store;
#  2. waits for the image's HEALTHCHECK (handlift-client --health) to pass;
#  3. streams tests/client/data through it with the image's own
#     handlift-client at 60 Hz (explicit profile) and prints RTT + accuracy;
#     with a host build of `handlift`, compares against `handlift lift
#     --sequence --defer-periodic-search` (the server's way; byte for byte);
#  4. calibrates a user in-stream (60-frame window), restarts the container
#     (SIGTERM drain) and checks that the returning user starts with the
#     profile stored on the volume;
#  5. removes the container and the volume (--keep leaves them).
# Usage: bash scripts/docker_run.sh [--keep]
# Environment: HANDLIFT_IMAGE (default localhost/handlift-server:latest),
#              HANDLIFT_PORT (default 50551; metrics on PORT+1),
#              HANDLIFT_BUILD_DIR (host build for step 3's comparison, default <repo>/build),
#              HANDLIFT_ULIMIT (nofile and nproc for the containers, default 16384: podman's
#              own defaults exceed what runc may set in some sandboxes, this one included).
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
image=${HANDLIFT_IMAGE:-localhost/handlift-server:latest}
port=${HANDLIFT_PORT:-50551}
build=${HANDLIFT_BUILD_DIR:-$root/build}
name=handlift-server-check
volume=handlift-profiles-check
ulimit_n=${HANDLIFT_ULIMIT:-16384}
run_args=(--runtime runc --network host --ulimit "nofile=$ulimit_n:$ulimit_n"
  --ulimit "nproc=$ulimit_n:$ulimit_n")
keep=0
[ "${1:-}" = "--keep" ] && keep=1
out=$(mktemp -d /tmp/handlift-docker-run.XXXXXX)
chmod 0777 "$out"  # the container's user (uid 10001) writes here
t0=$SECONDS
phase() { echo "== docker_run.sh: $1 (at $((SECONDS - t0)) s)"; }
fail() { echo "docker_run.sh: FAIL: $*" >&2; podman logs --tail 30 "$name" >&2 || true; exit 1; }
cleanup() {
  if ((keep == 0)); then
    podman rm -f "$name" >/dev/null 2>&1 || true
    podman volume rm -f "$volume" >/dev/null 2>&1 || true
  fi
}
trap cleanup EXIT

podman image exists "$image" || fail "no image $image (run scripts/docker_build.sh first)"
podman rm -f "$name" >/dev/null 2>&1 || true
podman volume rm -f "$volume" >/dev/null 2>&1 || true
podman volume create "$volume" >/dev/null

phase "start $image"
podman run -d --name "$name" "${run_args[@]}" \
  -e HANDLIFT_LISTEN="127.0.0.1:$port" -e HANDLIFT_METRICS_LISTEN="127.0.0.1:$((port + 1))" \
  -e HANDLIFT_HEALTH_TARGET="127.0.0.1:$port" -e HANDLIFT_CALIBRATION_FRAMES=60 \
  -v "$volume:/var/lib/handlift" "$image" >/dev/null

wait_healthy() {
  for _ in $(seq 1 60); do
    if podman healthcheck run "$name" >/dev/null 2>&1; then
      echo "health: $(podman inspect --format '{{.State.Health.Status}}' "$name" 2>/dev/null ||
        echo healthy) (podman healthcheck run: exit 0)"
      return 0
    fi
    sleep 1
  done
  fail "the health check did not pass within 60 s"
}
wait_healthy
echo "user in the container: $(podman exec "$name" id)"

client() {  # the image's own client, same network, fixture mounted read-only
  podman run --rm "${run_args[@]}" --no-healthcheck -v "$root/tests/client/data:/data:ro" \
    -v "$out:/out" --entrypoint handlift-client "$image" --target "127.0.0.1:$port" "$@"
}

phase "one lift through the container (60 Hz, explicit profile)"
client --camera /data/camera.json --input /data/keypoints2d.csv --output /out/poses.csv \
  --hand right --profile /data/profile.json --rate 60 --truth /data/joints3d.csv 2>&1 |
  tee "$out/lift.log"
grep -q "90/90 frames lifted" "$out/lift.log" || fail "not every frame was lifted"
if [ -x "$build/tools/handlift" ]; then
  "$build/tools/handlift" lift --camera "$root/tests/client/data/camera.json" \
    --input "$root/tests/client/data/keypoints2d.csv" --output "$out/reference.csv" \
    --hand right --profile "$root/tests/client/data/profile.json" --sequence \
    --defer-periodic-search 2>/dev/null
  if cmp -s "$out/poses.csv" "$out/reference.csv"; then
    echo "output: identical to the host's handlift lift --sequence ($(wc -l <"$out/poses.csv") lines)"
  else
    # Only meaningful when the image and $build come from the same sources;
    # the exact equality is tests/client/client_tool_test's job.
    max=$(paste -d, "$out/poses.csv" "$out/reference.csv" | awk -F, 'NR > 1 {
      for (i = 3; i <= 5; ++i) { d = $i - $(i + 5); if (d < 0) d = -d; if (d > m) m = d } }
      END { printf "%.4f", m }')
    echo "output: differs from $build's handlift lift --sequence by up to $max mm" \
      "(was the image built from the same sources?)"
  fi
fi
if command -v curl >/dev/null; then
  echo "metrics: $(curl -fsS "http://127.0.0.1:$((port + 1))/metrics" | grep -c '^handlift_') handlift_* samples"
fi

phase "calibrate user docker-check, restart, expect the stored profile"
client --camera /data/camera.json --input /data/keypoints2d.csv --output /out/calibrated.csv \
  --hand right --user docker-check --rate 120 --quiet 2>&1 | tee "$out/calibrate.log"
# The stream may end before Solve() does; the server still stores the
# result, and its SIGTERM drain waits for running calibrations.
podman restart --time 15 "$name" >/dev/null
podman logs "$name" 2>&1 | grep -F '"event":"calibration_done"' | tail -1 ||
  fail "no calibration_done in the server's log"
wait_healthy
client --camera /data/camera.json --input /data/keypoints2d.csv --output /out/returning.csv \
  --hand right --user docker-check --rate 120 2>&1 | tee "$out/returning.log"
grep -q "profile stored" "$out/returning.log" || fail "the returning user did not get the stored profile"
echo "volume: $(podman run --rm "${run_args[@]}" --no-healthcheck -v "$volume:/v:ro" \
  --entrypoint ls "$image" -la /v | tr '\n' ' ')"
phase "all checks passed"
