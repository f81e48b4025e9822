#!/usr/bin/env bash
# Load test of handlift-server against its own echo baseline, in one run:
# for each scenario, starts handlift-server --echo (the same gRPC service and
# messages, answered without lifting) and handlift-server on 127.0.0.1, runs
# handlift-loadgen once, sending the schedule to each server in turns of
# LOADTEST_INTERLEAVE_SLICE s (default 5; the first LOADTEST_INTERLEAVE_SETTLE
# s, default 0.1, of every turn not measured), stops them, and prints
# service / echo for throughput and latency. Interleaved, both are measured
# on the same machine: here its speed drifts over tens of seconds, and two
# windows one after the other compare two machines (docs/performance.md,
# session 23). --sequential runs the echo's window, then the service's, each
# server alone (the only way before session 23).
# Servers listen on 127.0.0.1 only (ephemeral ports) with a memory store;
# every step is bounded in time.
#
# Usage: scripts/loadtest.sh [--scenario open|closed|all] [--quick] [--pairs N]
#            [--interleave|--sequential] [--out DIR]
#   open    200 sessions x 60 Hz, open loop, 60 s measured after every session
#           has calibrated (acceptance 1: 0 errors, p99 <= 1.5 x echo p99)
#   closed  256 sessions, closed loop, 1 frame in flight each, 30 s measured
#           (acceptance 2: service frames/s >= 0.6 x echo frames/s)
#   --quick  10 s windows (a check of the script, not a measurement)
#   --sequential  each pair as two runs, the echo's then the service's, with
#           the echo report as the service's --baseline (NAME-echo.txt,
#           NAME-service.txt); --interleave (the default): one interleaved run
#           (NAME.txt); the reports are NAME-{echo,service}.json either way
#   --pairs N  N echo/service pairs of each scenario, the scenarios taken in
#           turn (open 1, closed 1, open 2, ...), and a last line per scenario
#           with the median ratio, its range and how many pairs met the
#           acceptance: one pair's ratio moves with the machine between its two
#           windows (docs/performance.md), N of them show how far. Reports are
#           NAME-K-{echo,service}.* for K = 1..N; with N = 1 (the default) NAME-*.
# Environment: HANDLIFT_BUILD_DIR (default <repo>/build) holds
#   server/handlift-server and bench/handlift-loadgen; LOADTEST_OPEN_SESSIONS,
#   LOADTEST_RATE, LOADTEST_OPEN_DURATION, LOADTEST_CLOSED_SESSIONS,
#   LOADTEST_WINDOW, LOADTEST_CLOSED_DURATION, LOADTEST_WORKERS (server
#   --workers, default 0 = one per core), LOADTEST_WARMUP_MAX (the service's
#   warm-up cap, default 240 s) override the scenario;
#   LOADTEST_SERVER_FLAGS adds flags to the service (not the echo) server,
#   e.g. "--calibration-nice 0"; LOADTEST_LOADGEN_FLAGS adds flags to both
#   load generator runs, e.g. "--pollers 2"; LOADTEST_FRAMES=1 also writes
#   every measured frame's times to NAME-{echo,service}-frames.csv (~60 MB
#   each for the open scenario); LOADTEST_DROP_CACHES=1 (root) drops the
#   clean page cache before each server starts, leaving a DAMON pageout
#   scheme nothing to reclaim meanwhile (docs/performance.md, run AN: it was
#   not what made the tail on this machine). LOADTEST_LOADGEN_CPUS: the
#   CPUs the generator's threads run on (handlift-loadgen --cpus), in both
#   runs of every pair; default: the last CPU when there are two or more, so
#   the generator's wake-ups preempt the server on one CPU and leave it the
#   others, as remote clients would (docs/performance.md, session 18); "all"
#   leaves it unconfined.
# A/B of two server configurations (not the acceptance): with
#   LOADTEST_BASELINE_FLAGS set (even to ""), the baseline is handlift-server
#   with those flags instead of --echo, labelled "baseline" (reports
#   NAME-baseline.*), and no acceptance is judged; e.g.
#   LOADTEST_BASELINE_FLAGS="--defer-periodic-search=false". LOADTEST_SERVICE_BIN
#   and LOADTEST_BASELINE_BIN (default: the build's handlift-server) compare
#   two builds. The p99 ratio's interval then says whether the two differ
#   by more than the machine moves (docs/performance.md, session 27).
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
build=${HANDLIFT_BUILD_DIR:-$root/build}
server_bin=$build/server/handlift-server
service_bin=${LOADTEST_SERVICE_BIN:-$server_bin}
baseline_bin=${LOADTEST_BASELINE_BIN:-$server_bin}
if [ -n "${LOADTEST_BASELINE_FLAGS+set}" ]; then
  base="baseline"
  # shellcheck disable=SC2206  # a list of flags
  base_flags=(${LOADTEST_BASELINE_FLAGS})
else
  base="echo"
  base_flags=(--echo)
fi
loadgen_bin=$build/bench/handlift-loadgen
scenario=all
quick=0
pairs=1
out=$root/loadtest-out
interleave=1
interleave_slice=${LOADTEST_INTERLEAVE_SLICE:-5}
interleave_settle=${LOADTEST_INTERLEAVE_SETTLE:-0.1}
while (($#)); do
  case "$1" in
    --scenario) scenario=${2:?}; shift 2 ;;
    --quick) quick=1; shift ;;
    --pairs) pairs=${2:?}; shift 2 ;;
    --out) out=${2:?}; shift 2 ;;
    --interleave) interleave=1; shift ;;
    --sequential) interleave=0; shift ;;
    -h|--help) sed -n '2,/^set -euo pipefail/{/^#/p}' "${BASH_SOURCE[0]}"; exit 0 ;;
    *) echo "loadtest: unknown argument $1" >&2; exit 2 ;;
  esac
done
case "$scenario" in open|closed|all) ;; *) echo "loadtest: --scenario open|closed|all" >&2; exit 2 ;; esac
[[ $pairs =~ ^[1-9][0-9]*$ ]] || { echo "loadtest: --pairs must be a positive integer, got '$pairs'" >&2; exit 2; }
for b in "$service_bin" "$baseline_bin" "$loadgen_bin"; do
  [ -x "$b" ] || { echo "loadtest: $b not built (cmake --build $build --target handlift-server handlift-loadgen)" >&2; exit 1; }
done
mkdir -p "$out"
if grep -qs '^on$' /sys/kernel/mm/damon/admin/kdamonds/*/state; then
  echo "loadtest: the kernel's DAMON monitor (kdamond) runs on this machine; its periodic" \
    "bursts of CPU reach open-loop tails, more beside a server holding much memory" \
    "(docs/performance.md). Each report gives its CPU over the window." >&2
fi

open_sessions=${LOADTEST_OPEN_SESSIONS:-200}
rate=${LOADTEST_RATE:-60}
open_duration=${LOADTEST_OPEN_DURATION:-60}
closed_sessions=${LOADTEST_CLOSED_SESSIONS:-256}
window=${LOADTEST_WINDOW:-1}
closed_duration=${LOADTEST_CLOSED_DURATION:-30}
# The service's window starts when every session has calibrated, or after
# this many seconds. 240: on a slow day 200 calibrations at nice 10 took up to
# 155 s here, and a window started with solves running measures them
# (docs/performance.md, session 14).
warmup_max=${LOADTEST_WARMUP_MAX:-240}
workers=${LOADTEST_WORKERS:-0}
allowed_cpus=$(sed -n 's/^Cpus_allowed_list:[[:space:]]*//p' /proc/self/status)
if [ "$(nproc)" -ge 2 ]; then
  loadgen_cpus=${LOADTEST_LOADGEN_CPUS:-${allowed_cpus##*[,-]}}
else
  loadgen_cpus=${LOADTEST_LOADGEN_CPUS:-all}
fi
cpus_flag=()
if [ "$loadgen_cpus" != all ]; then
  cpus_flag=(--cpus "$loadgen_cpus")
  echo "loadtest: the load generator runs on CPU $loadgen_cpus of $allowed_cpus" \
    "(LOADTEST_LOADGEN_CPUS=all: anywhere)" >&2
fi
if ((quick)); then open_duration=10; closed_duration=10; fi

server_pid=""
server_port=""
server_pids=()
# Stops every server started, each given 30 s to drain.
stop_servers() {
  local pid
  for pid in "${server_pids[@]}"; do kill -TERM "$pid" 2>/dev/null || true; done
  for pid in "${server_pids[@]}"; do
    for _ in $(seq 1 300); do
      kill -0 "$pid" 2>/dev/null || break
      sleep 0.1
    done
    kill -KILL "$pid" 2>/dev/null || true
    wait "$pid" 2>/dev/null || true
  done
  server_pids=()
  server_pid=""
}
trap stop_servers EXIT

# start_server BINARY LOG [extra flags]: sets server_pid and server_port
# (the servers started before it keep running until stop_servers).
start_server() {
  local bin=$1 log=$2; shift 2
  if [ "${LOADTEST_DROP_CACHES:-0}" = 1 ]; then
    sync
    echo 1 >/proc/sys/vm/drop_caches || { echo "loadtest: cannot drop caches (root?)" >&2; exit 1; }
  fi
  "$bin" --listen 127.0.0.1:0 --metrics-listen '' --store memory --max-sessions 1024 \
    --idle-timeout 120s --workers "$workers" --log-level warn "$@" >"$log" 2>&1 &
  server_pid=$!
  server_pids+=("$server_pid")
  server_port=""
  for _ in $(seq 1 200); do  # 20 s to start
    server_port=$(sed -n 's/^listening on 127\.0\.0\.1:\([0-9]*\).*/\1/p' "$log" | head -n1)
    [ -n "$server_port" ] && return 0
    kill -0 "$server_pid" 2>/dev/null || break
    sleep 0.1
  done
  echo "loadtest: handlift-server did not start; its log ($log):" >&2
  cat "$log" >&2
  exit 1
}

# run_pair NAME [loadgen flags]: the baseline (the echo) first, then the
# service with the baseline's report as its --baseline.
run_pair() {
  local name=$1; shift
  local base_frames=() service_frames=() base_warmup=()
  # A baseline that lifts calibrates its sessions too.
  [ "$base" = echo ] || base_warmup=(--warmup-until-calibrated --warmup-max "$warmup_max")
  if [ "${LOADTEST_FRAMES:-0}" = 1 ]; then
    base_frames=(--frames-csv "$out/$name-$base-frames.csv")
    service_frames=(--frames-csv "$out/$name-service-frames.csv")
  fi
  echo "== $name: $base (load average: $(cut -d' ' -f1-3 /proc/loadavg))"
  start_server "$baseline_bin" "$out/$name-$base-server.log" "${base_flags[@]}"
  # shellcheck disable=SC2086  # LOADTEST_LOADGEN_FLAGS is a list of flags
  "$loadgen_bin" --target "127.0.0.1:$server_port" --server-pid "$server_pid" --label "$base" \
    --json "$out/$name-$base.json" "${cpus_flag[@]}" "${base_warmup[@]}" "${base_frames[@]}" "$@" \
    ${LOADTEST_LOADGEN_FLAGS:-} | tee "$out/$name-$base.txt"
  stop_servers
  echo "== $name: service (load average: $(cut -d' ' -f1-3 /proc/loadavg))"
  # shellcheck disable=SC2086  # LOADTEST_SERVER_FLAGS is a list of flags
  start_server "$service_bin" "$out/$name-service-server.log" ${LOADTEST_SERVER_FLAGS:-}
  # shellcheck disable=SC2086
  "$loadgen_bin" --target "127.0.0.1:$server_port" --server-pid "$server_pid" --label service \
    --baseline "$out/$name-$base.json" --json "$out/$name-service.json" "${cpus_flag[@]}" \
    --warmup-until-calibrated --warmup-max "$warmup_max" "${service_frames[@]}" "$@" \
    ${LOADTEST_LOADGEN_FLAGS:-} |
    tee "$out/$name-service.txt"
  stop_servers
}

# run_interleaved NAME [loadgen flags]: the baseline (the echo) and the
# service both up, one generator run sending the schedule to each in turn
# (--interleave-target).
run_interleaved() {
  local name=$1; shift
  local frames=()
  if [ "${LOADTEST_FRAMES:-0}" = 1 ]; then
    frames=(--interleave-frames-csv "$out/$name-$base-frames.csv"
      --frames-csv "$out/$name-service-frames.csv")
  fi
  echo "== $name: $base and service interleaved, turns of ${interleave_slice} s" \
    "(load average: $(cut -d' ' -f1-3 /proc/loadavg))"
  start_server "$baseline_bin" "$out/$name-$base-server.log" "${base_flags[@]}"
  local base_pid=$server_pid base_port=$server_port
  # shellcheck disable=SC2086  # LOADTEST_SERVER_FLAGS is a list of flags
  start_server "$service_bin" "$out/$name-service-server.log" ${LOADTEST_SERVER_FLAGS:-}
  # shellcheck disable=SC2086  # LOADTEST_LOADGEN_FLAGS is a list of flags
  "$loadgen_bin" --target "127.0.0.1:$server_port" --server-pid "$server_pid" --label service \
    --interleave-target "127.0.0.1:$base_port" --interleave-server-pid "$base_pid" \
    --interleave-label "$base" --interleave-slice "$interleave_slice" \
    --interleave-settle "$interleave_settle" \
    --json "$out/$name-service.json" --interleave-json "$out/$name-$base.json" "${cpus_flag[@]}" \
    --warmup-until-calibrated --warmup-max "$warmup_max" "${frames[@]}" "$@" \
    ${LOADTEST_LOADGEN_FLAGS:-} | tee "$out/$name.txt"
  stop_servers
}

# The reports' name for pair K of scenario NAME: NAME with one pair,
# NAME-K with more; pair_names NAME lists them all.
pair_name() { if ((pairs == 1)); then echo "$1"; else echo "$1-$2"; fi; }
pair_names() { for k in $(seq 1 "$pairs"); do pair_name "$1" "$k"; done; }
run=run_pair
((interleave)) && run=run_interleaved
for k in $(seq 1 "$pairs"); do
  if [ "$scenario" = open ] || [ "$scenario" = all ]; then
    $run "$(pair_name open "$k")" --mode open --sessions "$open_sessions" --rate "$rate" \
      --duration "$open_duration" --warmup 5
  fi
  if [ "$scenario" = closed ] || [ "$scenario" = all ]; then
    $run "$(pair_name closed "$k")" --mode closed --sessions "$closed_sessions" --window "$window" \
      --duration "$closed_duration" --warmup 5
  fi
done

echo
echo "== service / $base, same run (reports in $out)"
for name in $(pair_names open) $(pair_names closed); do
  f=$out/$name-service.json
  [ -f "$f" ] || continue
  [ "$scenario" = all ] || [ "$scenario" = "${name%%-*}" ] || continue
  if command -v python3 >/dev/null; then
    python3 - "$f" "$name" "$base" <<'EOF'
import json, sys
r = json.load(open(sys.argv[1])); b = r["vs_baseline"]; lat = r["latency_ms"]["rtt"]
base = sys.argv[3]
e = json.load(open(sys.argv[1].replace("-service.json", f"-{base}.json")))
# The echo's CPU per frame tells how fast the host ran the machine in this
# pair: the open-loop ratio is higher when it is slow (docs/performance.md,
# session 26).
print(f"{sys.argv[2]:6s} errors {r['total_errors']}  frames/s {r['achieved_fps']:.0f} vs {base} "
      f"{b['baseline_achieved_fps']:.0f} (x{b['throughput_ratio']:.3f})  p50 {lat['p50']:.3f} ms "
      f"(x{b['rtt_p50_ratio']:.2f})  p99 {lat['p99']:.3f} ms vs {base} {b['baseline_rtt']['p99']:.3f} "
      f"(x{b['rtt_p99_ratio']:.2f})  p99.9 x{b['rtt_p99_9_ratio']:.2f}  "
      f"from-schedule p99 x{b['rtt_from_schedule_p99_ratio']:.2f}  "
      f"server {r['server']['cpu_us_per_frame']:.1f} us CPU/frame ({base} "
      f"{e['server']['cpu_us_per_frame']:.1f}), RSS {r['server']['rss_mb_peak']:.0f} MiB")
# The host's pauses in each window (the loadgen's real-time probe), so a
# ratio skewed by the machine rather than the server can be seen as such.
def host(x):
    h = x.get("host_probe", {})
    if not h.get("ran"):
        return "not run"
    return (f"{h['late_count']} wake-ups >= {h['threshold_ms']:g} ms late, "
            f"{h['late_total_ms']:.1f} ms in all, the worst {h['max_late_ms']:.1f} ms, "
            f"work unit p50 {h['work_us_p50']:.2f} us")
print(f"{'':6s} host probe: service {host(r)}; {base} {host(e)}")
def placement(x):
    g, m = x.get("loadgen_cpus", []), x.get("machine_cpus", [])
    return "anywhere" if g == m else f"CPU {','.join(map(str, g))} of {','.join(map(str, m))}"
print(f"{'':6s} generator: service {placement(r)}; {base} {placement(e)}")
if "interleave" in r:
    i = r["interleave"]
    print(f"{'':6s} interleaved: {i['turns']} turns of {i['slice_s']:g} s each, the first "
          f"{i['settle_s']:g} s of each not measured, over {i['span_s']:.0f} s")
# How far the p99 ratio moves over the run's pairs of turns (interleaved).
iv = b.get("rtt_p99_ratio_interval")
if iv:
    print(f"{'':6s} p99 ratio's {100 * iv['level']:.0f}% interval over its {iv['turn_pairs']} pairs "
          f"of turns: x{iv['low']:.2f}-x{iv['high']:.2f} (paired bootstrap)")
# The loadgen's reasons to doubt this ratio (ComparabilityCautions).
for c in b.get("cautions", []):
    print(f"{'':6s} caution: {c}")
EOF
  else
    summary=$out/$name.txt  # interleaved; a sequential pair's service run prints it
    ((interleave)) || summary=$out/$name-service.txt
    grep -h "vs $base" "$summary" || true
  fi
done

# Over the pairs: the median ratio and how many pairs met the acceptance
# (open: 0 errors and p99 <= 1.5 x echo; closed: frames/s >= 0.6 x echo).
if ((pairs > 1)) && command -v python3 >/dev/null; then
  echo
  echo "== over $pairs pairs"
  for scen in open closed; do
    [ "$scenario" = all ] || [ "$scenario" = "$scen" ] || continue
    files=()
    for name in $(pair_names "$scen"); do
      [ -f "$out/$name-service.json" ] && files+=("$out/$name-service.json")
    done
    ((${#files[@]})) || continue
    python3 - "$scen" "$base" "${files[@]}" <<'EOF'
import json, statistics, sys
scen, base, files = sys.argv[1], sys.argv[2], sys.argv[3:]
reports = [json.load(open(f)) for f in files]
if scen == "open":
    key, label, limit = "rtt_p99_ratio", f"p99 service / {base}", lambda x: x <= 1.5
else:
    key, label, limit = "throughput_ratio", f"frames/s service / {base}", lambda x: x >= 0.6
xs = [r["vs_baseline"][key] for r in reports]
met = [r["total_errors"] == 0 and limit(x) for r, x in zip(reports, xs)]
cautioned = [bool(r["vs_baseline"].get("cautions")) for r in reports]
line = (f"{scen:6s} {label}: median x{statistics.median(xs):.3f}, range x{min(xs):.3f}-"
        f"x{max(xs):.3f} ({', '.join(f'x{x:.3f}' for x in xs)})")
if base == "echo":  # the acceptances compare the service with its echo
    line += (f"; acceptance met in {sum(met)} of {len(xs)} pairs, "
             f"{sum(m and not c for m, c in zip(met, cautioned))} of them without a caution")
print(line)
EOF
    # Every pair's turns as one longer run: its p99 ratio, and how far that
    # moves over the pairs of turns (handlift-loadgen --pool-pair).
    if [ "$scen" = open ] && ((interleave)); then
      pool=()
      for f in "${files[@]}"; do pool+=(--pool-pair "$f,${f%-service.json}-$base.json"); done
      printf 'open   ' && "$loadgen_bin" "${pool[@]}" || true
    fi
  done
fi
