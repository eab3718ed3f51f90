#!/usr/bin/env bash
# The coarse-grid quality table: the 64^3 x 64 pairs registered on a 32^4 grid
# (register --grid) and measured at 64^4 (docs/method.md §6), with and without the full-resolution
# projection, next to the error on the solve grid itself.
# Usage: scripts/grid_quality.sh [WORKDIR] [GRID]   (needs the 64^3 x 64 bakes, a release build)
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
bin=$root/target/release/l0flow
data=$root/../shared/data/mantaflow
work=${1:-/tmp/l0flow-grid}
grid=${2:-32x32x32x32}
mkdir -p "$work"
echo "| pair, dir | initial (64^4) | solve grid $grid | at 64^4, no refine | at 64^4, refined (default) | s register | s error |"
echo "|---|---|---|---|---|---|---|"
for pair in droplets dambreak; do
  for dir in A:B B:A; do
    s=${dir%:*}; t=${dir#*:}
    f=$work/${pair}_${s}2${t}.npz
    t0=$(date +%s.%N)
    $bin register $data/$pair/$s $data/$pair/$t --grid $grid -o $f -q > /dev/null
    t1=$(date +%s.%N)
    solve=$(python3 -c "import json;print('%.4f'%json.load(open('${f%.npz}.json'))['final_error'])")
    plain=$($bin error $data/$pair/$s $data/$pair/$t --flow $f --refine 0 --json)
    t2=$(date +%s.%N)
    refined=$($bin error $data/$pair/$s $data/$pair/$t --flow $f --json)
    t3=$(date +%s.%N)
    get() { python3 -c "import json,sys;print('%.4f'%json.loads(sys.argv[1])[sys.argv[2]])" "$1" "$2"; }
    printf "| %s %s→%s | %s | %s | %s | %s | %.1f | %.1f |\n" $pair $s $t \
      "$(get "$refined" initial_error)" "$solve" "$(get "$plain" error)" "$(get "$refined" error)" \
      "$(echo "$t1 - $t0" | bc)" "$(echo "$t3 - $t2" | bc)"
  done
done
