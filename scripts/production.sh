#!/usr/bin/env bash
# Production scale on real bakes: the 128³ × 128-frame droplets takes A, B and
# their simulated half-way take M (scripts/bake128.sh bakes what is missing), registered on
# a coarse grid both ways and interpolated (two-way, α = 0.5, the defaults: material scheme,
# volume kept) at full resolution frame by frame; wall time and peak RSS of every stage
# (/usr/bin/time), then the in-between against M (the error of docs/method.md §6, M's separate pieces) and
# against a cross-fade, for --grid 64⁴ and 32⁴.
# Usage: scripts/production.sh [WORKDIR] [CACHE]   (needs a release build; bakes need the
# data generator's bpy venv; the cross-fade needs python3 with numpy)
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
bin=${L0FLOW:-$root/target/release/l0flow}
work=${1:-/tmp/l0flow-production}
cache=${2:-/tmp/bpygen/cache}
"$root/scripts/bake128.sh" "$cache"
A=$cache/droplets_A_uni128 B=$cache/droplets_B_uni128 M=$cache/droplets_M_uni128
mkdir -p "$work" && cd "$work"
stage() { # name command...: one line "name: wall s, peak RSS MiB"
  local name=$1; shift
  /usr/bin/time -f "%e %M" -o "$name.time" "$@" > "$name.log" 2>&1
  read -r wall kb < "$name.time"
  printf "%-28s %8.1f s  %6.0f MiB\n" "$name" "$wall" "$(echo "$kb / 1024" | bc -l)"
}
for g in ${GRIDS:-64 32}; do
  grid=${g}x${g}x${g}x${g}
  stage "register A->B --grid $g" "$bin" -q register "$A" "$B" --grid $grid -o a2b_$g.npz
  stage "register B->A --grid $g" "$bin" -q register "$B" "$A" --grid $grid -o b2a_$g.npz
  rm -rf out_$g
  stage "interpolate (grid $g)" "$bin" interpolate "$A" "$B" --flow-ab a2b_$g.npz \
    --flow-ba b2a_$g.npz --alpha 0.5 -o out_$g
  stage "error vs M (grid $g)" "$bin" -q error out_$g/alpha_0.50 "$M" --json
  cp "error vs M (grid $g).log" err_$g.json
done
if [ ! -f crossfade.npy ]; then
  ${PY:-/tmp/bpyenv/bin/python} - "$A" "$B" "$root/../shared/datagen" <<'PY'
import os, sys
sys.path.insert(0, sys.argv[3])
import numpy as np
from uni_reader import stack_sequence
a, _ = stack_sequence(os.path.join(sys.argv[1], "data"))
b, _ = stack_sequence(os.path.join(sys.argv[2], "data"))
a += b; a *= 0.5
np.save("crossfade.npy", a.astype(np.float32))
PY
fi
stage "error vs M (cross-fade)" "$bin" -q error crossfade.npy "$M" --json
cp "error vs M (cross-fade).log" err_fade.json
# The contact sheet: A, the cross-fade, the in-between (first grid), M, B.
g0=$(echo ${GRIDS:-64 32} | cut -d' ' -f1)
"$bin" -q preview "$A" crossfade.npy out_$g0/alpha_0.50 "$M" "$B" -o sheet.png --columns 8
python3 - ${GRIDS:-64 32} <<'PY'
import json, sys
fade = json.load(open("err_fade.json"))
def row(name, r):
    c = {k["min_cells"]: k for k in r["pieces"]["classes"]}
    pct = lambda v: "-" if v is None else "%.1f %%" % (100 * v)
    print("%-22s error %.4f %% (%.2fx the cross-fade)  M's piece cells covered %s  "
          "pieces >= 256 cells half covered %s of %d" % (name, r["error"],
          r["error"] / fade["error"], pct(c[8]["recall"]), pct(c[256]["half_covered"]),
          c[256]["pieces"]))
row("cross-fade", fade)
for g in sys.argv[1:]:
    row("grid %s, full-res apply" % g, json.load(open("err_%s.json" % g)))
PY
