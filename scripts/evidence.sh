#!/usr/bin/env bash
# docs/droplets_alpha05.png: rows A, plain cross-fade (A+B)/2, l0flow's two-way α = 0.5,
# B; columns frames. Needs python3 with numpy (for the cross-fade) and a demo run.
set -euo pipefail
bin=${L0FLOW:-target/release/l0flow}
out=${1:-/tmp/l0flow-evidence}
mkdir -p "$out"
"$bin" -q demo -o "$out/demo"
python3 - "$out" <<'PY'
import sys, os
sys.path.insert(0, os.path.join("..", "shared", "datagen"))
import numpy as np
from uni_reader import stack_sequence
A, _ = stack_sequence("data/droplets/A"); B, _ = stack_sequence("data/droplets/B")
np.save(os.path.join(sys.argv[1], "crossfade.npy"), (0.5 * (A + B)).astype(np.float32))
PY
"$bin" -q preview data/droplets/A "$out/crossfade.npy" "$out/demo/alpha_0.50" data/droplets/B \
  -o docs/droplets_alpha05.png --columns 8
"$bin" -q preview data/droplets/A "$out/crossfade.npy" "$out/demo/alpha_0.50" data/droplets/B \
  -o docs/droplets_alpha05_slice.png --columns 8 --slice
echo "wrote docs/droplets_alpha05.png and docs/droplets_alpha05_slice.png"
