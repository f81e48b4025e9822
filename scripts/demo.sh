#!/usr/bin/env bash
# The main job: starts handlift-server on its embedded defaults (gRPC on
# 127.0.0.1:50051, /metrics on 127.0.0.1:9464, SQLite profile store in the
# working directory) and streams a demo sequence of hands through it with
# handlift-client at 60 Hz, printing live RTT and accuracy:
#   1. a new user: the session calibrates the hand in-stream from the first
#      frames while poses keep flowing, then switches to the calibrated profile
#      and stores it;
#   2. the same user again: the stored profile is used from the first frame.
# Then the offline accuracy table of the paper's protocol (handlift eval) on
# the shared STB B1Counting sequence (or, without ../shared, on the demo's).
# The stream is a synthetic user's (below, prepare_data).
# Usage: bash scripts/demo.sh          (builds first if needed)
# Environment: HANDLIFT_BUILD_DIR (default <repo>/build), HANDLIFT_SHARED_DIR
#              (default <repo>/../shared), HANDLIFT_DEMO_OUT (default <repo>/out/demo),
#              HANDLIFT_DEMO_SIGMA (pixel noise, default 2).
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
build=${HANDLIFT_BUILD_DIR:-$root/build}
shared=${HANDLIFT_SHARED_DIR:-$root/../shared}
out=${HANDLIFT_DEMO_OUT:-$root/out/demo}
sigma=${HANDLIFT_DEMO_SIGMA:-2}
handlift="$build/tools/handlift"
server_bin="$build/server/handlift-server"
client_bin="$build/client/handlift-client"
server_pid=

ensure_built() {
  if [ ! -f "$build/build.ninja" ]; then
    bash "$root/scripts/setup.sh"
  fi
  cmake --build "$build" -j "${HANDLIFT_JOBS:-$(nproc)}" \
    --target handlift handlift-server handlift-client >/dev/null
}

stop_server() {
  if [ -n "$server_pid" ] && kill -0 "$server_pid" 2>/dev/null; then
    kill -TERM "$server_pid"    # graceful drain: in-flight frames answered, store flushed
    wait "$server_pid" || true
  fi
  server_pid=
}
trap stop_server EXIT

# Prepares $data (camera.json, keypoints2d.csv, joints3d.csv) and $hand: a
# synthetic user (varied proportions, natural motion, head-mounted camera)
# with 2D keypoints at detector-like noise. (STB's own sequence is not
# streamed: its first seconds are frontal views in which the wrist's ray lies
# in its constraint circle's plane, the ambiguous case of paper 2.4 that the
# calibrator skips, so an in-stream calibration window of them calibrates
# nothing; STB is evaluated offline at the end instead.)
prepare_data() {
  data="$out/data"
  mkdir -p "$data"
  hand=right
  echo "== demo sequence: a synthetic user, 1200 frames (20 s at 60 Hz), 2D noise $sigma px"
  "$handlift" synth --output-dir "$data" --frames 1200 --seed 7 --hand right \
    --camera egocentric --sigma "$sigma" | head -1
}

# kappa_I (wrist -> index MCP, mm) of the first frame's ground truth: the one
# length monocular 2D cannot give (the paper takes it from the ground truth too).
kappa_index_mm() {
  awk -F, 'NR == 1 { next }
           first == "" { first = $1 }
           $1 == first && $2 == 0 { x0 = $3; y0 = $4; z0 = $5 }
           $1 == first && $2 == 5 { x5 = $3; y5 = $4; z5 = $5 }
           END { printf "%.2f", sqrt((x5-x0)^2 + (y5-y0)^2 + (z5-z0)^2) }' "$data/joints3d.csv"
}

start_server() {
  echo "== starting handlift-server on its defaults (in $out)"
  rm -f "$out"/handlift_profiles.sqlite*   # a fresh store: the demo user is new
  (cd "$out" && exec "$server_bin" > "$out/server.stdout" 2> "$out/server.log") &
  server_pid=$!
  for _ in $(seq 1 100); do
    if grep -q '^listening on' "$out/server.stdout" 2>/dev/null; then
      sed 's/^/   /' "$out/server.stdout"
      return 0
    fi
    if ! kill -0 "$server_pid" 2>/dev/null; then
      echo "handlift-server did not start:" >&2
      cat "$out/server.log" >&2
      exit 1
    fi
    sleep 0.1
  done
  echo "handlift-server did not report its port within 10 s" >&2
  exit 1
}

stream() {
  local title=$1 output=$2
  echo
  echo "== $title"
  "$client_bin" --camera "$data/camera.json" --input "$data/keypoints2d.csv" \
    --output "$output" --hand "$hand" --rate 60 --user demo-user --scale-mm "$kappa" \
    --truth "$data/joints3d.csv"
}

main() {
  ensure_built
  mkdir -p "$out"
  prepare_data
  kappa=$(kappa_index_mm)
  start_server
  stream "new user: calibrates in-stream (kappa_I = $kappa mm given), then tracks" \
    "$out/lifted_first_session.csv"
  stream "returning user: the stored profile from the first frame" \
    "$out/lifted_returning.csv"
  stop_server
  echo
  if [ -f "$shared/data/stb_b1counting/joints3d.csv" ]; then
    echo "== offline: STB B1Counting with the paper's protocol (handlift eval, profile from its 3D)"
    "$handlift" eval --dataset "$shared/data/stb_b1counting" --hand left --sigma 0,3,5 \
      --joints fl11,all --calibrate gt --out-dir "$out/eval_stb"
  else
    echo "== offline: the demo sequence with the paper's protocol (../shared is absent: no STB)"
    "$handlift" eval --dataset "$data" --hand "$hand" --sigma 0,3,5 --joints fl11,all \
      --calibrate gt --out-dir "$out/eval"
  fi
  echo
  echo "3D poses (CSV, mm), server log and PCK curves are in $out/"
}

main "$@"
