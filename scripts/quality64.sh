#!/usr/bin/env bash
# The 64^4 quality table on the shared pairs: L2, and L0 with projection (whose report also
# holds the L0 error before projection), with wall time and peak RSS.
# Usage: scripts/quality64.sh [DATA_ROOT] [OUT_DIR]
set -euo pipefail
root=${1:-../shared/data/mantaflow}; out=${2:-/tmp/l0flow-quality64}
bin=${L0FLOW:-target/release/l0flow}
mkdir -p "$out"
printf "%-10s %-4s %9s %9s %9s %9s %8s %8s %9s\n" pair dir initial L2 L0 L0+proj sL2 sL0p peakGiB
for pair in droplets dambreak; do
  for dir in a2b b2a; do
    if [ $dir = a2b ]; then s=$root/$pair/A; t=$root/$pair/B; else s=$root/$pair/B; t=$root/$pair/A; fi
    /usr/bin/time -f "%M" -o "$out/$pair-$dir-l2.rss" "$bin" -q register "$s" "$t" -o "$out/$pair-$dir-l2.npz" --method l2 --no-project >/dev/null
    /usr/bin/time -f "%M" -o "$out/$pair-$dir-l0p.rss" "$bin" -q register "$s" "$t" -o "$out/$pair-$dir-l0p.npz" --method l0 --project >/dev/null
    python3 - "$out" "$pair-$dir" <<'PY'
import json, sys
out, name = sys.argv[1], sys.argv[2]
l2 = json.load(open(f"{out}/{name}-l2.json")); l0 = json.load(open(f"{out}/{name}-l0p.json"))
rss = max(int(open(f"{out}/{name}-{m}.rss").read().split()[-1]) for m in ("l2", "l0p")) / 2**20
pair, d = name.split("-")
print("%-10s %-4s %9.4f %9.4f %9.4f %9.4f %8.1f %8.1f %9.2f" % (pair, d, l0["initial_error"], l2["final_error"],
      l0["projection"]["error_before"], l0["final_error"], l2["seconds"], l0["seconds"], rss))
PY
  done
done
