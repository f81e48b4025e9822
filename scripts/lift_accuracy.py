#!/usr/bin/env python3
"""Paired accuracy comparison of handlift binaries on synthetic users.

Lifter changes that move the error by a per cent or two cannot be judged on
STB alone: it is one sequence, and any change to a tracked stream's path
shifts its errors both ways. This makes N synthetic users (`handlift synth`,
seeded: every binary gets the same sequences, the same noise and the user's
true profile), lifts each as a stream (`handlift eval --sequence`) with every
binary, and prints the mean AUCs and errors per noise level and joint set,
then each binary's per-user difference from the first in the unaligned
error, with its standard error, so that a difference can be told from the
noise of the sample.

Usage: scripts/lift_accuracy.py [--users 96] [--frames 600]
           [--sigma 0.3,1,3,5] [--joints fl11,all] BINARY [BINARY ...]
  BINARY: a handlift executable; copy one aside before rebuilding to
  compare the two. Users alternate right and left hands; every third is
  seen by the frontal camera, the others by the egocentric one.
Not part of the test suite. Instructions per frame: scripts/lift_instructions.sh;
STB averaged over noise seeds: scripts/eval_seeds.sh.
"""
import argparse
import math
import os
import statistics
import subprocess
import sys
import tempfile


def eval_rows(binary, data, hand, sigma, joints, seed, out_dir):
    out = subprocess.run(
        [binary, 'eval', '--dataset', data, '--hand', hand, '--profile',
         os.path.join(data, 'profile.json'), '--sequence', '--sigma', sigma, '--joints', joints,
         '--seed', str(seed), '--out-dir', out_dir],
        check=True, capture_output=True, text=True).stdout
    rows = {}
    in_table = False
    for line in out.splitlines():
        if line.startswith('sigma_px'):
            in_table = True
            continue
        fields = line.split()
        if in_table and len(fields) >= 6:
            rows[(float(fields[0]), fields[1])] = tuple(float(x) for x in fields[2:6])
        elif in_table:
            in_table = False
    if not rows:
        sys.exit(f'lift_accuracy.py: no results from {binary} on {data}:\n{out}')
    return rows


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--users', type=int, default=96)
    ap.add_argument('--frames', type=int, default=600)
    ap.add_argument('--sigma', default='0.3,1,3,5')
    ap.add_argument('--joints', default='fl11,all')
    ap.add_argument('binaries', nargs='+')
    args = ap.parse_args()
    for b in args.binaries:
        if not os.access(b, os.X_OK):
            sys.exit(f'lift_accuracy.py: {b}: not an executable')
    if args.users < 2:
        sys.exit('lift_accuracy.py: --users must be at least 2 (for a standard error)')
    results = {b: {} for b in args.binaries}
    with tempfile.TemporaryDirectory() as work:
        for u in range(1, args.users + 1):
            data = os.path.join(work, f'user{u}')
            hand = 'left' if u % 2 else 'right'
            camera = 'frontal' if u % 3 == 0 else 'egocentric'
            subprocess.run([args.binaries[0], 'synth', '--output-dir', data, '--frames',
                            str(args.frames), '--seed', str(100 + u), '--camera', camera, '--hand',
                            hand], check=True, stdout=subprocess.DEVNULL)
            for b in args.binaries:
                for key, row in eval_rows(b, data, hand, args.sigma, args.joints, u,
                                          os.path.join(work, 'out')).items():
                    results[b].setdefault(key, []).append(row)
    keys = sorted(results[args.binaries[0]])
    names = [os.path.basename(b) for b in args.binaries]
    print(f'mean over {args.users} users: AUC aligned, AUC unaligned, error aligned mm, '
          'error unaligned mm')
    print('%-6s %-5s ' % ('sigma', 'joints') + ' | '.join('%-28s' % n for n in names))
    for k in keys:
        cells = []
        for b in args.binaries:
            rows = results[b][k]
            cells.append('%6.4f %6.4f %6.2f %6.2f' %
                         tuple(statistics.mean(r[i] for r in rows) for i in range(4)))
        print('%-6g %-5s ' % k + ' | '.join(cells))
    if len(args.binaries) < 2:
        return
    print(f'\nunaligned error, per-user difference from {names[0]}: mean +- standard error')
    print('%-6s %-5s ' % ('sigma', 'joints') + ' | '.join('%-28s' % n for n in names[1:]))
    for k in keys:
        base = [r[3] for r in results[args.binaries[0]][k]]
        cells = []
        for b in args.binaries[1:]:
            d = [r[3] - x for r, x in zip(results[b][k], base)]
            m = statistics.mean(d)
            se = statistics.stdev(d) / math.sqrt(len(d))
            cells.append('%+7.3f +- %5.3f mm (%+5.1f %%)' % (m, se, 100 * m / statistics.mean(base)))
        print('%-6g %-5s ' % k + ' | '.join(cells))


if __name__ == '__main__':
    main()
