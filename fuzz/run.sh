#!/usr/bin/env bash
# Runs every fuzz target for a bounded time, seeded from fuzz/seeds/<target>; the full
# libFuzzer log of each goes to fuzz/logs/<target>.log, crash inputs to artifacts/<target>/.
# Usage: fuzz/run.sh [SECONDS_PER_TARGET] [TARGET...]  (needs nightly and cargo-fuzz)
set -uo pipefail
cd "$(dirname "$0")"
secs=${1:-300}
shift || true
targets=("$@")
[ ${#targets[@]} -eq 0 ] && targets=(uni npy_field flow vdb)
mkdir -p logs
cargo +nightly fuzz build -O >logs/build.log 2>&1 || { cat logs/build.log; exit 1; }
for t in "${targets[@]}"; do
  mkdir -p corpus/$t artifacts/$t
  cargo +nightly fuzz run -O "$t" corpus/$t seeds/$t -- \
    -max_total_time="$secs" -max_len=65536 -rss_limit_mb=4096 -print_final_stats=1 \
    -artifact_prefix=artifacts/$t/ >logs/$t.log 2>&1
  rc=$?
  execs=$(grep -o 'stat::number_of_executed_units: *[0-9]*' logs/$t.log | grep -o '[0-9]*$')
  echo "$t: exit $rc, ${execs:-?} executions in $secs s, corpus $(ls corpus/$t | wc -l), crashes $(ls artifacts/$t | wc -l)"
done
