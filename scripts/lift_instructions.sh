#!/usr/bin/env bash
# Instructions per lifted frame, counted by valgrind's callgrind: a measure of
# the lifter's cost that does not move with the machine's load, for A/B tests
# of lifter changes on a noisy or shared machine (timings on this project's
# 2-core VM vary by 15 % from run to run; instruction counts repeat exactly).
#
# For each --sigma, writes one synthetic user's sequence (`handlift synth`,
# seeded, so every binary gets the same input) and lifts it in order as the
# server does (`handlift lift --sequence`, tracking on), counting only the
# instructions inside SequenceLifter::Lift: not the CSV I/O, not the table
# build. Prints, per binary and sigma, instructions per frame, the mean
# reprojection residual, and whether the lifted joints are byte-identical to
# the first binary's.
#
# Usage: scripts/lift_instructions.sh [--frames N] [--sigma 0.3,1,3]
#            [--joints all|fl11] [--seed S] [HANDLIFT_BINARY ...]
#   Default binary: ${HANDLIFT_BUILD_DIR:-<repo>/build}/tools/handlift.
#   Copy a binary aside before rebuilding to compare the two.
# Needs valgrind (`apt-get install valgrind`); not part of the test suite.
# Instruction counts are not times: a change that trades instructions for
# divisions, square roots or cache misses needs a timing too (bench/lift_bench).
set -euo pipefail

repo=$(cd "$(dirname "$0")/.." && pwd)
frames=1200
sigmas=0.3,1,3
joints=all
seed=7
binaries=()
while (($#)); do
  case $1 in
    --frames) frames=$2; shift 2 ;;
    --sigma) sigmas=$2; shift 2 ;;
    --joints) joints=$2; shift 2 ;;
    --seed) seed=$2; shift 2 ;;
    -h|--help) sed -n '2,21p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
    -*) echo "lift_instructions.sh: unknown option $1" >&2; exit 2 ;;
    *) binaries+=("$1"); shift ;;
  esac
done
case $joints in all|fl11) ;; *) echo "lift_instructions.sh: --joints must be all or fl11" >&2; exit 2 ;; esac
if ((${#binaries[@]} == 0)); then binaries=("${HANDLIFT_BUILD_DIR:-$repo/build}/tools/handlift"); fi
command -v valgrind >/dev/null || { echo "lift_instructions.sh: needs valgrind (apt-get install valgrind)" >&2; exit 1; }
for b in "${binaries[@]}"; do
  [[ -x $b ]] || { echo "lift_instructions.sh: $b: not an executable" >&2; exit 1; }
done

work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

# The paper's 11 input keypoints (MediaPipe order): wrist, thumb MCP, the
# four finger MCPs and the five tips.
fl11='^(0|2|5|9|13|17|4|8|12|16|20)$'

printf '%-40s %6s %6s %14s %10s  %s\n' binary sigma joints instr/frame residual output
IFS=, read -ra sigma_list <<<"$sigmas"
for sigma in "${sigma_list[@]}"; do
  data=$work/sigma$sigma
  "${binaries[0]}" synth --output-dir "$data" --frames "$frames" --seed "$seed" --sigma "$sigma" >/dev/null
  input=$data/keypoints2d.csv
  if [[ $joints == fl11 ]]; then
    awk -F, -v re="$fl11" 'NR == 1 || $2 ~ re' "$data/keypoints2d.csv" >"$data/fl11.csv"
    input=$data/fl11.csv
  fi
  for i in "${!binaries[@]}"; do
    b=${binaries[$i]}
    out=$work/out$i-$sigma.csv
    log=$work/log$i-$sigma.txt
    valgrind --tool=callgrind --callgrind-out-file="$work/cg.out" \
      '--toggle-collect=handlift::SequenceLifter::Lift(*' \
      "$b" lift --camera "$data/camera.json" --input "$input" --output "$out" \
      --hand right --profile "$data/profile.json" --sequence >"$log" 2>&1 || {
      echo "lift_instructions.sh: $b failed:" >&2; tail -5 "$log" >&2; exit 1; }
    ir=$(sed -n 's/.*I *refs: *\([0-9,]*\).*/\1/p' "$log" | tr -d ,)
    lifted=$(sed -n 's/.*: \([0-9]*\)\/[0-9]* frames lifted.*/\1/p' "$log")
    residual=$(sed -n 's/.*mean reprojection residual \([0-9.]*\) px.*/\1/p' "$log")
    if [[ -z $ir || -z $lifted || $lifted == 0 ]]; then
      echo "lift_instructions.sh: could not read the counts from $b's output:" >&2
      cat "$log" >&2
      exit 1
    fi
    same=first
    if ((i > 0)); then
      if cmp -s "$work/out0-$sigma.csv" "$out"; then same=identical; else same=differs; fi
    fi
    printf '%-40s %6s %6s %14d %8s px  %s\n' "$b" "$sigma" "$joints" $((ir / lifted)) "$residual" "$same"
  done
done
