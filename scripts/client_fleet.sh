#!/usr/bin/env bash
# What a fleet of devices running the client library costs the server: N
# handlift-client processes (each its own connection, as N devices would
# have) stream one synthetic user's keypoints at R Hz through a fresh
# handlift-server on 127.0.0.1, with an explicit profile (no calibration, so
# every frame is a lift like a tracked session's). Prints, per client binary:
# the server's CPU per frame (from /proc, over the streaming only), the TCP
# segments per frame on loopback (/proc/net/snmp InSegs, both directions, so
# nothing else should use TCP meanwhile), the clients' summed CPU per frame
# (perf stat task-clock; process start and CSV parsing included), and the
# median over the sessions of their RTT p50 and p99 (the 10th of 20 values,
# rounded down for an even count).
#
# handlift-loadgen measures the server under the acceptance loads with its
# own client; this measures the client library itself, e.g. an A/B of two
# library builds: give each handlift-client binary, and they run in turn,
# --pairs times (the machine drifts, so compare within a pair).
#
# Usage: scripts/client_fleet.sh [--sessions N] [--rate HZ] [--frames F]
#            [--pairs K] [HANDLIFT_CLIENT_BINARY ...]
#   Defaults: 20 sessions x 60 Hz x 1200 frames, 1 pair, the client in
#   ${HANDLIFT_BUILD_DIR:-<repo>/build}/client/handlift-client. Copy a binary
#   aside before rebuilding to compare the two.
# Needs perf (linux-perf); not part of the test suite. A run takes F / R
# seconds per binary and pair (20 s by default).
set -euo pipefail

repo=$(cd "$(dirname "$0")/.." && pwd)
build=${HANDLIFT_BUILD_DIR:-$repo/build}
sessions=20
rate=60
frames=1200
pairs=1
clients=()
while (($#)); do
  case "$1" in
    --sessions) sessions=${2:?}; shift 2 ;;
    --rate) rate=${2:?}; shift 2 ;;
    --frames) frames=${2:?}; shift 2 ;;
    --pairs) pairs=${2:?}; shift 2 ;;
    -h|--help) sed -n '2,/^set -euo pipefail/{/^#/p}' "$0"; exit 0 ;;
    -*) echo "client_fleet: unknown option $1" >&2; exit 2 ;;
    *) clients+=("$1"); shift ;;
  esac
done
for n in "$sessions" "$frames" "$pairs"; do
  if ! [[ $n =~ ^[1-9][0-9]*$ ]]; then
    echo "client_fleet: --sessions, --frames and --pairs take a positive integer, not '$n'" >&2
    exit 2
  fi
done
if ! [[ $rate =~ ^[0-9]+([.][0-9]+)?$ ]] || [[ $rate =~ ^0+([.]0*)?$ ]]; then
  echo "client_fleet: --rate takes a positive number of Hz, not '$rate'" >&2
  exit 2
fi
((${#clients[@]})) || clients=("$build/client/handlift-client")
server_bin=$build/server/handlift-server
handlift=$build/tools/handlift
for b in "$server_bin" "$handlift" "${clients[@]}"; do
  [ -x "$b" ] || { echo "client_fleet: $b is not built" >&2; exit 1; }
done
command -v perf >/dev/null || { echo "client_fleet: needs perf (apt-get install linux-perf)" >&2; exit 1; }

work=$(mktemp -d)
server_pid=
cleanup() {
  if [ -n "$server_pid" ]; then kill -TERM "$server_pid" 2>/dev/null || true; wait "$server_pid" 2>/dev/null || true; fi
  rm -rf "$work"
}
trap cleanup EXIT
"$handlift" synth --output-dir "$work/data" --frames "$frames" --seed 7 --hand right \
  --camera egocentric --sigma 1 >/dev/null

# The median of the numbers on stdin, one per line (the lower one of an even count).
median() { sort -n | awk '{a[NR] = $1} END {print (NR ? a[int((NR + 1) / 2)] : "nan")}'; }

# run_fleet CLIENT: one measurement; prints its line.
run_fleet() {
  local client=$1
  "$server_bin" --listen 127.0.0.1:0 --metrics-listen '' --store memory \
    >"$work/server.out" 2>"$work/server.log" &
  server_pid=$!
  local port=
  for _ in $(seq 200); do
    port=$(sed -n 's/^listening on .*:\([0-9][0-9]*\).*/\1/p' "$work/server.out" | head -1)
    [ -n "$port" ] && break
    sleep 0.05
  done
  [ -n "$port" ] || { echo "client_fleet: the server did not start: $(cat "$work/server.log")" >&2; exit 1; }
  local tck c0 c1 s0 s1 pids=()
  tck=$(getconf CLK_TCK)
  c0=$(awk '{print $14 + $15}' "/proc/$server_pid/stat")
  s0=$(awk '/^Tcp:/ && $2 ~ /^[0-9]/ {print $11}' /proc/net/snmp)
  for i in $(seq "$sessions"); do
    perf stat -x, -e task-clock -o "$work/c$i.perf" -- "$client" --target "127.0.0.1:$port" \
      --camera "$work/data/camera.json" --input "$work/data/keypoints2d.csv" \
      --profile "$work/data/profile.json" --hand right --rate "$rate" --quiet \
      --output "$work/c$i.csv" >"$work/c$i.out" 2>&1 &
    pids+=($!)
  done
  local failed=0
  for p in "${pids[@]}"; do wait "$p" || failed=$((failed + 1)); done
  c1=$(awk '{print $14 + $15}' "/proc/$server_pid/stat")
  s1=$(awk '/^Tcp:/ && $2 ~ /^[0-9]/ {print $11}' /proc/net/snmp)
  kill -TERM "$server_pid"; wait "$server_pid" || true
  server_pid=
  if ((failed)); then
    echo "client_fleet: $failed of $sessions clients failed; the first one's output:" >&2
    for i in $(seq "$sessions"); do
      if ! grep -q ' 0 failed' "$work/c$i.out"; then cat "$work/c$i.out" >&2; break; fi
    done
    exit 1
  fi
  local lifted ccpu p50 p99
  lifted=$(cat "$work"/c*.out | awk '/frames lifted/ {split($2, a, "/"); s += a[1]} END {print s + 0}')
  ccpu=$(cat "$work"/c*.perf | awk -F, '$3 == "task-clock" {s += $1} END {print s + 0}')
  p50=$(cat "$work"/c*.out | grep -o 'RTT p50 [0-9.]*' | awk '{print $3}' | median)
  p99=$(cat "$work"/c*.out | grep -o ' p99 [0-9.]*' | awk '{print $2}' | median)
  awk -v b="$client" -v f="$lifted" -v c=$((c1 - c0)) -v t="$tck" -v s=$((s1 - s0)) -v cc="$ccpu" \
      -v p50="$p50" -v p99="$p99" -v n="$sessions" -v r="$rate" 'BEGIN {
    if (f == 0) { print "client_fleet: no frame was lifted" > "/dev/stderr"; exit 1 }
    printf "%s: %d x %g Hz, %d frames lifted; server %.1f us CPU/frame; %.2f TCP segments/frame; clients %.1f us CPU/frame; RTT p50 %s ms, p99 %s ms (medians over sessions)\n",
      b, n, r, f, c / t / f * 1e6, s / f, cc * 1000 / f, p50, p99 }'
  rm -f "$work"/c*
}

for k in $(seq "$pairs"); do
  ((pairs > 1)) && echo "== pair $k of $pairs"
  for c in "${clients[@]}"; do run_fleet "$c"; done
done
