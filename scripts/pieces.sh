#!/usr/bin/env bash
# Error and separate-piece measures (docs/method.md §6) of `register` on both pairs, both directions,
# for one set of register flags (docs/defaults.md §4).
# Usage: scripts/pieces.sh DATA_ROOT OUT_DIR LABEL [register flags...]
#   DATA_ROOT holds droplets/{A,B} and dambreak/{A,B} (data/, or a folder of 64³ × 64 bakes)
# Prints: pair dir label error% recall(≥8) half-covered(≥8) recall(≥32) half-covered(≥32) pieces(≥32) seconds
set -euo pipefail
root=$1; out=$2; label=$3; shift 3
bin=${L0FLOW:-target/release/l0flow}
mkdir -p "$out"
for pair in ${PAIRS:-droplets dambreak}; do
  for dir in ${DIRS:-a2b b2a}; do
    if [ $dir = a2b ]; then s=$root/$pair/A; t=$root/$pair/B; else s=$root/$pair/B; t=$root/$pair/A; fi
    f=$out/$pair-$dir-$label
    "$bin" -q register "$s" "$t" -o "$f.npz" "$@" >/dev/null
    python3 - "$f.json" "$pair" "$dir" "$label" <<'PY'
import json, sys
r = json.load(open(sys.argv[1]))
c = {k["min_cells"]: k for k in r["pieces"]["classes"]}
pct = lambda v: "-" if v is None else "%.1f" % (100 * v)
print("%-9s %-4s %-14s %8.4f %6s %6s %6s %6s %4d %7.1f" % (sys.argv[2], sys.argv[3], sys.argv[4],
      r["final_error"], pct(c[8]["recall"]), pct(c[8]["half_covered"]),
      pct(c[32]["recall"]), pct(c[32]["half_covered"]), c[32]["pieces"], r["seconds"]))
PY
  done
done
