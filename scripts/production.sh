#!/usr/bin/env bash
# Production resolution (issue 9), reproducible: a synthetic 128^3 x 128-frame pair made by
# upsampling the shared 64^3 x 64 droplets pair, registered on a 32^4 grid, interpolated
# (two-way, alpha 0.5) at full resolution frame by frame; peak RSS for 64 and 128 frames.
# Usage: scripts/production.sh [WORKDIR]   (needs ../shared/data and a release build)
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
bin=$root/target/release/l0flow
data=$root/../shared/data/mantaflow/droplets
work=${1:-/tmp/l0flow-production}
mkdir -p "$work" && cd "$work"
for s in A B; do
  [ -d $s/data ] || $bin resample $data/$s --grid 128x128x128x128 -o $s/data -q
done
for frames in 64 128; do
  r="--frames 1..$frames"
  /usr/bin/time -f "register A->B $frames frames: %e s, peak RSS %M KB" \
    $bin register A B $r --grid 32x32x32x32 -o a2b_$frames.npz -q > /dev/null
  /usr/bin/time -f "register B->A $frames frames: %e s, peak RSS %M KB" \
    $bin register B A $r --grid 32x32x32x32 -o b2a_$frames.npz -q > /dev/null
  /usr/bin/time -f "interpolate 128^3 x $frames frames: %e s, peak RSS %M KB" \
    $bin interpolate A B $r --flow-ab a2b_$frames.npz --flow-ba b2a_$frames.npz \
      --alpha 0.5 -o out_$frames -v
done
