#!/usr/bin/env bash
# Quality table: initial / L2 / L0 / L0+projection error for both pairs, both directions.
# Usage: scripts/quality.sh DATA_ROOT OUT_DIR [extra register flags...]
#   DATA_ROOT holds droplets/{A,B} and dambreak/{A,B} (e.g. data/ or ../shared/data/mantaflow)
set -euo pipefail
root=${1:-data}; out=${2:-/tmp/l0flow-quality}; shift 2 || true
bin=${L0FLOW:-target/release/l0flow}
mkdir -p "$out"
printf "%-10s %-4s %9s %9s %9s %9s %8s %8s\n" pair dir initial L2 L0 L0+proj sL2 sL0p
for pair in droplets dambreak; do
  for dir in a2b b2a; do
    if [ $dir = a2b ]; then s=$root/$pair/A; t=$root/$pair/B; else s=$root/$pair/B; t=$root/$pair/A; fi
    j() { python3 -c "import json,sys; d=json.load(open('$1')); print(d['$2'])"; }
    "$bin" -q register "$s" "$t" -o "$out/$pair-$dir-l2.npz" --method l2 --no-project "$@" >/dev/null
    "$bin" -q register "$s" "$t" -o "$out/$pair-$dir-l0.npz" --method l0 --no-project "$@" >/dev/null
    "$bin" -q register "$s" "$t" -o "$out/$pair-$dir-l0p.npz" --method l0 --project "$@" >/dev/null
    printf "%-10s %-4s %9.4f %9.4f %9.4f %9.4f %8.2f %8.2f\n" $pair $dir \
      "$(j $out/$pair-$dir-l0.json initial_error)" "$(j $out/$pair-$dir-l2.json final_error)" \
      "$(j $out/$pair-$dir-l0.json final_error)" "$(j $out/$pair-$dir-l0p.json final_error)" \
      "$(j $out/$pair-$dir-l2.json seconds)" "$(j $out/$pair-$dir-l0p.json seconds)"
  done
done
