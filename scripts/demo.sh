#!/usr/bin/env bash
# The main job. For now: lift the shared STB B1Counting sequence (left hand)
# with the paper's protocol and print the accuracy table (handlift eval); if
# ../shared is absent, the same on a synthetic sequence made here.
# Usage: bash scripts/demo.sh          (builds first if needed)
# Environment: HANDLIFT_BUILD_DIR (default <repo>/build), HANDLIFT_SHARED_DIR
#              (default <repo>/../shared), HANDLIFT_DEMO_OUT (default <repo>/out/demo).
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
build=${HANDLIFT_BUILD_DIR:-$root/build}
shared=${HANDLIFT_SHARED_DIR:-$root/../shared}
out=${HANDLIFT_DEMO_OUT:-$root/out/demo}
handlift="$build/tools/handlift"

ensure_built() {
  if [ ! -f "$build/build.ninja" ]; then
    bash "$root/scripts/setup.sh"
  else
    cmake --build "$build" -j "${HANDLIFT_JOBS:-$(nproc)}" --target handlift >/dev/null
  fi
}

# The paper's Table 1 settings on a dataset folder: FL^a (profile fitted to
# the 3D ground truth) at sigma 0/3/5 px from 11 and from 21 keypoints, then
# FL^{a,e} (profile estimated from the 2D alone, kappa_I from the ground truth).
evaluate() {
  local dataset=$1 hand=$2 name=$3
  echo "== $name: FL^a (profile calibrated from the 3D ground truth)"
  "$handlift" eval --dataset "$dataset" --hand "$hand" --sigma 0,3,5 --joints fl11,all \
    --calibrate gt --out-dir "$out/$name-fl_a"
  echo
  echo "== $name: FL^{a,e} (profile estimated from the 2D keypoints, kappa_I known)"
  "$handlift" eval --dataset "$dataset" --hand "$hand" --sigma 0,3 --joints fl11 \
    --calibrate 2d --out-dir "$out/$name-fl_ae"
}

demo_stb() {
  evaluate "$shared/data/stb_b1counting" left stb_b1counting
}

demo_synthetic() {
  echo "== ../shared is absent ($shared): using a synthetic sequence instead of STB"
  "$handlift" synth --output-dir "$out/synthetic" --frames 1500 --seed 7 --hand right \
    --camera egocentric
  echo
  evaluate "$out/synthetic" right synthetic
}

main() {
  ensure_built
  mkdir -p "$out"
  if [ -f "$shared/data/stb_b1counting/joints3d.csv" ]; then
    demo_stb
  else
    demo_synthetic
  fi
  echo
  echo "PCK curves (CSV, SVG) are in $out/"
}

main "$@"
