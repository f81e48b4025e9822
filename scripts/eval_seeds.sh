#!/usr/bin/env bash
# The mean of `handlift eval` over noise seeds: one seed's figures for a
# sequence move by up to +-0.005 AUC between builds that differ only in
# rounding (a tracking gate decision flips and the sequence continues
# differently), so comparisons of lifter changes use the mean over many.
#
# Usage: scripts/eval_seeds.sh [--bin PATH] [--seeds N] [--dataset DIR] [-- EVAL ARGS...]
#   --bin      the handlift binary (default build/tools/handlift)
#   --seeds    seeds 1..N (default 30)
#   --dataset  default ../shared/data/stb_b1counting
#   EVAL ARGS  default: --hand left --sigma 0,3,5 --joints fl11,all --calibrate gt --sequence
# Prints, per noise level and keypoint set, the mean aligned and unaligned AUC
# and frames/s. Exit 1 if an eval fails.
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
bin=$root/build/tools/handlift
seeds=30
dataset=$root/../shared/data/stb_b1counting
while [ $# -gt 0 ]; do
  case "$1" in
    --bin) bin=$2; shift 2 ;;
    --seeds) seeds=$2; shift 2 ;;
    --dataset) dataset=$2; shift 2 ;;
    --) shift; break ;;
    *) echo "eval_seeds: unknown argument $1 (see the header)" >&2; exit 2 ;;
  esac
done
args=("$@")
[ ${#args[@]} -gt 0 ] || args=(--hand left --sigma 0,3,5 --joints fl11,all --calibrate gt --sequence)
[ -x "$bin" ] || { echo "eval_seeds: no handlift binary at $bin (--bin)" >&2; exit 1; }
[ -d "$dataset" ] || { echo "eval_seeds: no dataset at $dataset (--dataset)" >&2; exit 1; }
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
for s in $(seq 1 "$seeds"); do
  "$bin" eval --dataset "$dataset" "${args[@]}" --seed "$s" --out-dir "$tmp/out" > "$tmp/seed$s.txt"
done
echo "mean over seeds 1..$seeds: ${args[*]}"
echo "sigma_px  joints  AUC_aligned  AUC_unaligned  frames/s"
cat "$tmp"/seed*.txt | awk '$1 ~ /^[0-9.]+$/ && NF >= 8 {
    k = $1 " " $2; al[k] += $3; un[k] += $4; fps[k] += $8; n[k]++
  } END {
    for (k in al) { split(k, p, " "); printf "%8s  %-6s  %11.4f  %13.4f  %8.0f\n", p[1], p[2], al[k] / n[k], un[k] / n[k], fps[k] / n[k] }
  }' | sort -n -k1,1 -k2,2
