#!/usr/bin/env python3
"""Lines up a load test's frames with the kernel's DAMON thread (kdamond).

This machine runs DAMON on physical memory (paddr, 500 ms sampling, a pageout
scheme), whose thread wakes every ~510 ms and runs for a few ms, or for up to
~28 ms when other processes hold much active memory. This script says how
much of an open-loop run's tail overlaps those bursts.

Capture (root; tracefs, kernel-side filter so the cost is nil), then run the
load test with LOADTEST_FRAMES=1 and save the trace:
  T=/sys/kernel/tracing; mount -t tracefs nodev $T 2>/dev/null
  echo mono > $T/trace_clock
  echo 'prev_comm ~ "kdamond*" || next_comm ~ "kdamond*"' \
    > $T/events/sched/sched_switch/filter
  echo 1 > $T/events/sched/sched_switch/enable; echo > $T/trace
  LOADTEST_FRAMES=1 scripts/loadtest.sh --scenario open --out OUT
  cat $T/trace > OUT/kdamond.trace
Usage: scripts/kdamond_overlap.py OUT/kdamond.trace OUT/open-service.json \
         OUT/open-service-frames.csv
Prints the bursts inside the measured window (count, CPU), the share of all
frames and of the frames over the window's p99 (round trip from the scheduled
send) whose lifetime overlaps a burst, and the p99 without those frames.
"""
import bisect
import csv
import json
import re
import sys


def bursts_from_trace(path):
    """kdamond's on-CPU intervals (seconds, CLOCK_MONOTONIC), runs less than
    3 ms apart merged into one burst: [start, end, cpu_seconds]."""
    pat = re.compile(r'\[(\d+)\].*?(\d+\.\d+): sched_switch: prev_comm=(\S+) '
                     r'.*?==> next_comm=(\S+)')
    on, runs = {}, []
    with open(path) as f:
        for line in f:
            m = pat.search(line)
            if not m:
                continue
            cpu, t, prev, nxt = int(m[1]), float(m[2]), m[3], m[4]
            if nxt.startswith('kdamond'):
                on[cpu] = t
            if prev.startswith('kdamond') and cpu in on:
                runs.append((on.pop(cpu), t))
    runs.sort()
    bursts = []
    for a, b in runs:
        if bursts and a - bursts[-1][1] < 0.003:
            bursts[-1][1] = max(bursts[-1][1], b)
            bursts[-1][2] += b - a
        else:
            bursts.append([a, b, b - a])
    return bursts


def main(trace, report, frames):
    r = json.load(open(report))
    w0 = r['window_start_monotonic_ns'] * 1e-9
    window = r['measured_window_s']
    bursts = [b for b in bursts_from_trace(trace) if w0 <= b[0] < w0 + window]
    if not bursts:
        sys.exit(f'{trace}: no kdamond burst inside the window of {report}')
    cpu = sorted(b[2] for b in bursts)
    print(f'{report}: {len(bursts)} kdamond bursts in the {window:.0f} s window, '
          f'on-CPU {1e3 * sum(cpu):.0f} ms ({100 * sum(cpu) / window:.2f}% of one '
          f'core); per burst p50 {1e3 * cpu[len(cpu) // 2]:.1f} ms, max '
          f'{1e3 * cpu[-1]:.1f} ms')
    starts = [b[0] for b in bursts]

    def overlaps(t0, t1):
        i = bisect.bisect_right(starts, t1) - 1
        while i >= 0 and bursts[i][1] >= t0 - 0.05:  # no burst is longer than 50 ms
            if bursts[i][1] >= t0:
                return True
            i -= 1
        return False

    rows = []
    with open(frames) as f:
        rd = csv.DictReader(f)
        for row in rd:
            if not row['received_ms']:
                continue
            s = w0 + 1e-3 * float(row['scheduled_ms'])
            e = w0 + 1e-3 * float(row['received_ms'])
            rows.append((e - s, overlaps(s, e)))
    rows.sort()
    n = len(rows)
    p99 = rows[int(0.99 * n)][0]
    tail = rows[int(0.99 * n):]
    clean = [d for d, o in rows if not o]
    print(f'  {n} frames, {100 * sum(o for _, o in rows) / n:.1f}% overlap a burst; of the '
          f'{len(tail)} over the p99 ({1e3 * p99:.3f} ms from schedule), '
          f'{100 * sum(o for _, o in tail) / len(tail):.1f}%')
    print(f'  p99 from schedule without the overlapping frames '
          f'{1e3 * clean[int(0.99 * len(clean))]:.3f} ms; p99.9 '
          f'{1e3 * rows[int(0.999 * n)][0]:.3f} ms, without '
          f'{1e3 * clean[int(0.999 * len(clean))]:.3f} ms')


if __name__ == '__main__':
    if len(sys.argv) != 4:
        sys.exit(__doc__)
    main(*sys.argv[1:])
