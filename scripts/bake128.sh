#!/usr/bin/env bash
# Bake the 128^3 x 128-frame droplets takes A, B and the half-way M with
# the Blender/mantaflow scene generator used to bake data/ (not part of this repository), skipping those already baked, and say how long each took.
# 128 frames at 48 fps keep the simulated time of the 64^3 x 64 bakes (24 fps, time scale 0.5).
# Usage: scripts/bake128.sh [CACHE]   (CACHE defaults to /tmp/bpygen/cache; needs the
# generator's bpy venv at $PY, default /tmp/bpyenv/bin/python). Bakes stay out of git.
set -u
root=$(cd "$(dirname "$0")/.." && pwd)
gen=$root/../shared/datagen/gen_scene.py
PY=${PY:-/tmp/bpyenv/bin/python}
cache=${1:-/tmp/bpygen/cache}
mkdir -p "$cache"
for v in A B M; do
  out=$cache/droplets_${v}_uni128
  if [ -f "$out/bake_info.json" ]; then echo "skip $out (baked)"; continue; fi
  rm -rf "$out"
  t0=$(date +%s)
  nice -n 10 "$PY" "$gen" --scene droplets --variant $v --res 128 --frames 128 --fps 48 \
    --time-scale 0.5 --format UNI --cache "$out" > "$out.log" 2>&1
  rc=$?
  echo "droplets $v 128^3 x 128: rc=$rc, $(( $(date +%s) - t0 )) s (log $out.log)"
done
