#!/usr/bin/env bash
# Writes docs/performance.md: today's timings and memory, made by the current release build.
#
# Usage: scripts/performance_page.sh [DATA64] [OUT.md]
#   DATA64  optional folder holding droplets/{A,B} and dambreak/{A,B}: Blender/mantaflow
#           bakes at 64³ × 64 frames (the 64⁴ rows are left out without it)
#   OUT.md  default docs/performance.md
# Environment: L0FLOW (the binary; default target/release/l0flow), MACHINE (a description
# of the machine for the page), RUNS (repeats of the 32⁴ timings, default 5), GPU=0 to
# leave out the GPU rows, WORK (scratch folder).
# Needs: a release build, /usr/bin/time, python3 (no packages). The GPU rows run on
# whatever adapter wgpu finds (lavapipe, Mesa's software Vulkan, where there is no GPU).
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
cd "$root"
data64=${1:-}
out=${2:-docs/performance.md}
bin=${L0FLOW:-target/release/l0flow}
runs=${RUNS:-5}
work=${WORK:-$(mktemp -d)}
mkdir -p "$work"
[ -x "$bin" ] || { echo "no $bin: cargo build --release first" >&2; exit 1; }

cpu=$(grep -m1 "model name" /proc/cpuinfo | cut -d: -f2- | sed 's/^ *//')
mem=$(awk '/MemTotal/ {printf "%.0f GiB", $2 / 1048576}' /proc/meminfo)
machine=${MACHINE:-"$(nproc)-core $cpu, $mem"}
version=$("$bin" --version)
commit=$(git rev-parse --short=9 HEAD 2>/dev/null || echo unknown)
dirty=$(git status --porcelain --untracked-files=no 2>/dev/null | grep -q . && echo " (with uncommitted changes)" || true)

# timed NAME command...: runs it under /usr/bin/time; appends "wall_s rss_kib" to $work/NAME.t
timed() { local n=$1; shift; /usr/bin/time -f "%e %M" -a -o "$work/$n.t" "$@" >"$work/$n.log" 2>&1; }
# row LABEL NAME: a markdown row "label | runs | min s | median s | peak RSS"
row() {
  python3 - "$work/$2.t" "$1" <<'PY'
import statistics, sys
path, label = sys.argv[1:]
rows = [l.split() for l in open(path) if l.strip() and l.split()[0][0].isdigit()]
w = sorted(float(r[0]) for r in rows); rss = max(int(r[1]) for r in rows) / 2**20
print("| %s | %d | %.2f | %.2f | %.2f GiB |" % (label, len(w), w[0], statistics.median(w), rss))
PY
}

load0=$(cut -d' ' -f1-3 /proc/loadavg)
rows=""
echo "demo…" >&2
timed demo "$bin" -q demo -o "$work/demo"
rows+="$(row "\`l0flow demo\` (32⁴ pair, both ways, in-between, sheet)" demo)"$'\n'
echo "32⁴ registrations…" >&2
for i in $(seq "$runs"); do
  timed reg32 "$bin" -q register data/droplets/A data/droplets/B -o "$work/d32.npz"
  timed reg32l2 "$bin" -q register data/droplets/A data/droplets/B -o "$work/d32l2.npz" --method l2 --no-project
done
"$bin" -q register data/droplets/B data/droplets/A -o "$work/d32ba.npz"
for i in $(seq "$runs"); do
  timed mid32 "$bin" -q interpolate data/droplets/A data/droplets/B --flow-ab "$work/d32.npz" \
    --flow-ba "$work/d32ba.npz" --alpha 0.5 -o "$work/mid32"
done
rows+="$(row "register, 32⁴ droplets A→B, L0 (default)" reg32)"$'\n'
rows+="$(row "register, 32⁴ droplets A→B, L2 (\`--method l2 --no-project\`)" reg32l2)"$'\n'
rows+="$(row "interpolate, 32⁴ droplets, two-way, α = 0.5" mid32)"$'\n'

if [ -n "$data64" ]; then
  echo "64⁴ registrations…" >&2
  for pair in droplets dambreak; do
    timed "reg64$pair" "$bin" -q register "$data64/$pair/A" "$data64/$pair/B" -o "$work/${pair}64.npz"
    rows+="$(row "register, 64⁴ $pair A→B, L0 (default)" "reg64$pair")"$'\n'
  done
  timed reg64l2 "$bin" -q register "$data64/droplets/A" "$data64/droplets/B" -o "$work/d64l2.npz" --method l2 --no-project
  rows+="$(row "register, 64⁴ droplets A→B, L2" reg64l2)"$'\n'
  "$bin" -q register "$data64/droplets/B" "$data64/droplets/A" -o "$work/droplets64ba.npz"
  timed mid64 "$bin" -q interpolate "$data64/droplets/A" "$data64/droplets/B" --flow-ab "$work/droplets64.npz" \
    --flow-ba "$work/droplets64ba.npz" --alpha 0.5 -o "$work/mid64"
  rows+="$(row "interpolate, 64⁴ droplets, two-way, α = 0.5" mid64)"$'\n'
  timed grid64 "$bin" -q register "$data64/droplets/A" "$data64/droplets/B" --grid 32x32x32x32 -o "$work/grid64.npz"
  rows+="$(row "register, 64⁴ droplets A→B on a 32⁴ grid (\`--grid 32x32x32x32\`)" grid64)"$'\n'
fi

gpurows=""
if [ "${GPU:-1}" != 0 ]; then
  echo "GPU…" >&2
  if timed gpu32 "$bin" -q register data/droplets/A data/droplets/B -o "$work/g32.npz" --backend gpu --json; then
    adapter=$(python3 -c "import json; r = json.load(open('$work/g32.json')); b = r.get('backend'); print(b if isinstance(b, str) else json.dumps(b))" 2>/dev/null || echo "?")
    for i in $(seq 2 "$runs"); do
      timed gpu32 "$bin" -q register data/droplets/A data/droplets/B -o "$work/g32.npz" --backend gpu
    done
    gpurows+="$(row "register, 32⁴ droplets A→B, L0, \`--backend gpu\`" gpu32)"$'\n'
    errs=$(python3 -c "import json; g = json.load(open('$work/g32.json')); c = json.load(open('$work/d32.json')); print('%.6f %% on the GPU, %.6f %% on the CPU' % (g['final_error'], c['final_error']))")
  else
    gpurows="(no GPU adapter found: \`$(tail -1 "$work/gpu32.log")\`)"$'\n'
    adapter="none"; errs=""
  fi
fi

echo "kernel bandwidth…" >&2
"$bin" bench --size 32 > "$work/bench32.txt" 2>&1 || true

load1=$(cut -d' ' -f1-3 /proc/loadavg)
today=$(date -u +%Y-%m-%d)
{
cat <<EOF
# Performance

<!-- Generated by scripts/performance_page.sh; do not edit by hand: run it again. -->

Made on $today by \`scripts/performance_page.sh\` with \`$version\`, from commit
\`$commit\`$dirty, on $machine, default parameters. Wall time and peak resident memory
from \`/usr/bin/time\`, reading and writing included; each row's runs one after another.
The machine's load average (1, 5, 15 minutes) was $load0 when the script started and
$load1 when it ended, on $(nproc) cores: above $(nproc), other jobs shared the cores and
every time here is longer than on an idle machine by up to that ratio. Compare rows made
in one run of the script, not against another day's.

## End to end, CPU backend

| job | runs | min s | median s | peak RSS |
|---|---|---|---|---|
${rows}
EOF
if [ -n "$data64" ]; then cat <<EOF
The 64⁴ rows use bakes of the droplets and dam-break scenes at 64³ cells × 64 frames (the
script takes their folder). A 4D solve holds its whole grid; above about 64³ × 64 frames,
solve on a coarse grid (\`--grid\`, the last row) and apply the flow at full resolution
([the tutorial](tutorial.md#3-register-both-ways), step 3).
EOF
fi
if [ "${GPU:-1}" != 0 ]; then cat <<EOF

## GPU backend

Adapter: \`$adapter\`. ${errs:+Final error $errs.}

| job | runs | min s | median s | peak RSS |
|---|---|---|---|---|
${gpurows}
Where no GPU is present the adapter is lavapipe, Mesa's software Vulkan, running the
compute shaders on the same CPU cores: it is for testing the shaders, not for speed. On a
hardware GPU use \`--backend gpu\` or \`--backend auto\`.
EOF
fi
cat <<EOF

## Kernels

\`l0flow bench --size 32\`: each kernel's time and achieved bandwidth against the machine's
copy bandwidth, measured in the same run (\`--compare\` adds the GPU backend).

\`\`\`text
$(cat "$work/bench32.txt")
\`\`\`

\`l0flow register … --profile\` prints the same split for a real run.

## Reproduce

\`\`\`sh
cargo build --release
scripts/performance_page.sh [DATA64]      # writes this page
\`\`\`
EOF
} > "$out"
echo "wrote $out" >&2
