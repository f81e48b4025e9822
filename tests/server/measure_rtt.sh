#!/usr/bin/env bash
# Measures one stream's RTT and the server's CPU per frame on loopback:
# starts handlift-server (memory store, no /metrics) with any extra flags
# given (e.g. --echo), samples its idle CPU for 10 s, then runs
# server_rtt_probe at 60 Hz for 20 s and at 1000 Hz for 5 s.
#   tests/server/measure_rtt.sh [BUILD_DIR] [server flags...]
set -euo pipefail
build=${1:-build-server}
shift || true
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
"$build/server/handlift-server" --listen=127.0.0.1:0 --store=memory --metrics-listen= \
  --log-level=warn "$@" >"$tmp/out" 2>"$tmp/err" &
pid=$!
for _ in $(seq 50); do grep -q listening "$tmp/out" 2>/dev/null && break; sleep 0.1; done
port=$(sed -n 's/listening on 127.0.0.1:\([0-9]*\).*/\1/p' "$tmp/out")
[ -n "$port" ] || { cat "$tmp/err"; kill "$pid"; exit 1; }
cpu() { awk '{print $14 + $15}' "/proc/$pid/stat"; }
c0=$(cpu); sleep 10; c1=$(cpu)
echo "server flags: $* ; load: $(cut -d' ' -f1-3 /proc/loadavg); idle CPU: $((c1 - c0)) ticks in 10 s"
"$build/tests/server/server_rtt_probe" --target "127.0.0.1:$port" --rate 60 --seconds 20 --server-pid "$pid"
"$build/tests/server/server_rtt_probe" --target "127.0.0.1:$port" --rate 1000 --seconds 5 --server-pid "$pid"
kill -TERM "$pid"
wait "$pid"
