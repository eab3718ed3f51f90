#!/usr/bin/env bash
# The speed of a parameter space's points (docs/spaces.md, "Speed and memory"): a
# four-take grid space built at 32³ × 32 (the bundled droplets2d corners) and, when the
# 64³ corners are given, at 64³ × 64; then the centre (four takes, the nearest scheme) and
# an edge's middle (the pair in-between), each REPEAT times, with the time `space at`
# reports for the in-between itself and the whole command's wall time and peak memory.
#
#   scripts/space_speed.sh [--space64 DIR_WITH_s0_h0_s1_h0_s0_h1_s1_h1] [--repeat N] [--work DIR]
#
# Run on an idle machine: every figure is one process at a time.
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=${L0FLOW_BIN:-target/release/l0flow}
WORK=$(mktemp -d)
SPACE64=""
REPEAT=3
while [ $# -gt 0 ]; do
  case "$1" in
    --space64) SPACE64=$2; shift 2 ;;
    --repeat) REPEAT=$2; shift 2 ;;
    --work) WORK=$2; shift 2 ;;
    *) echo "unknown argument $1" >&2; exit 2 ;;
  esac
done
[ -x "$BIN" ] || cargo build --release -p l0flow-cli

measure() {  # label space point
  local label=$1 space=$2 at=$3
  for i in $(seq "$REPEAT"); do
    local out="$WORK/out_$label"
    rm -rf "$out"
    /usr/bin/time -f "%e %M" -o "$WORK/time" "$BIN" space at "$space" --at "$at" -o "$out" > "$WORK/log"
    local inner wall kb
    inner=$(grep -o '[0-9.]* s)' "$WORK/log" | tr -d ' s)')
    read -r wall kb < "$WORK/time"
    printf '%-28s %-10s in-between %6.2f s   command %6.2f s   peak %5.2f GiB\n' \
      "$label" "$at" "$inner" "$wall" "$(awk -v k="$kb" 'BEGIN { print k / 1048576 }')"
  done
}

build() {  # name s0_h0 s1_h0 s0_h1 s1_h1
  local name=$1
  if grep -qs '"complete": true' "$WORK/$name/space.json"; then
    echo "$name: already built in $WORK (its registrations reused)"
    return
  fi
  local t0=$SECONDS
  "$BIN" -q space build --take "0,0=$2" --take "1,0=$3" --take "0,1=$4" --take "1,1=$5" \
    -o "$WORK/$name" > /dev/null 2>&1
  echo "$name: built in $((SECONDS - t0)) s (12 registrations)"
}

echo "# $(date -u +%F) commit $(git rev-parse --short HEAD) $(nproc) cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs)"
build s32 data/droplets/A data/droplets/B data/droplets2d/s0_h1 data/droplets2d/s1_h1
measure "32³ centre (nearest)" "$WORK/s32" 0.5,0.5
measure "32³ edge (pair)" "$WORK/s32" 0.5,0
if [ -n "$SPACE64" ]; then
  build s64 "$SPACE64/s0_h0" "$SPACE64/s1_h0" "$SPACE64/s0_h1" "$SPACE64/s1_h1"
  measure "64³ centre (nearest)" "$WORK/s64" 0.5,0.5
  measure "64³ edge (pair)" "$WORK/s64" 0.5,0
fi
