#!/usr/bin/env bash
# EXPERIMENTS.md, reproducible: `l0flow experiment` on the bundled 32^4 pairs (with their
# simulated in-betweens M and the wave failure case) and on the shared 64^4 pairs.
# The 64^4 M variants and wave need the datagen venv (scripts/bake_wave.py explains it);
# without them the 64^4 run skips the comparison against M and the wave.
# Usage: scripts/experiments.sh [OUT]   (default docs/experiments; a release build)
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
bin=$root/target/release/l0flow
out=${1:-$root/docs/experiments}
py=${PY:-/tmp/bpyenv/bin/python}
cache=${CACHE:-/tmp/bpygen/cache}
$bin experiment $root/data/droplets $root/data/dambreak $root/data/wave -o $out/32 -q
pairs=/tmp/l0flow-pairs64
mkdir -p $pairs
list=()
for s in droplets dambreak wave; do
  mkdir -p $pairs/$s
  if [ $s != wave ]; then
    ln -sfn $root/../shared/data/mantaflow/$s/A $pairs/$s/A
    ln -sfn $root/../shared/data/mantaflow/$s/B $pairs/$s/B
  fi
  for v in A B M; do
    [ $s != wave ] && [ $v != M ] && continue
    if [ ! -d $cache/${s}_${v}_uni64/data ] && [ -x $py ]; then
      script=$root/../shared/datagen/gen_scene.py; [ $s = wave ] && script=$root/scripts/bake_wave.py
      $py $script --scene $s --variant $v --res 64 --frames 64 --fps 24 --time-scale 0.5 \
        --cache $cache/${s}_${v}_uni64 > $cache/${s}_${v}_uni64.log 2>&1 || true
    fi
    [ -d $cache/${s}_${v}_uni64/data ] && ln -sfn $cache/${s}_${v}_uni64 $pairs/$s/$v
  done
  [ -e $pairs/$s/A ] && [ -e $pairs/$s/B ] && list+=($pairs/$s)
done
$bin experiment "${list[@]}" -o $out/64 -q
