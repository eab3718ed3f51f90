#!/usr/bin/env bash
# Parameter sweep: for each line of flags on stdin, register every case and print the
# final errors (percent, docs/method.md §6) and seconds. Cases: droplets/dambreak x a2b/b2a.
# Usage: scripts/sweep.sh DATA_ROOT < configs.txt
root=${1:-data}
bin=${L0FLOW:-target/release/l0flow}
cases=${CASES:-"droplets:a2b droplets:b2a dambreak:a2b dambreak:b2a"}
while read -r flags; do
  [ -z "$flags" ] && continue
  line="$flags |"
  tot=0
  for c in $cases; do
    pair=${c%%:*}; dir=${c##*:}
    if [ $dir = a2b ]; then s=$root/$pair/A; t=$root/$pair/B; else s=$root/$pair/B; t=$root/$pair/A; fi
    r=$($bin -q register $s $t -o /tmp/sweep.npz $flags --json | python3 -c "import json,sys; d=json.load(sys.stdin); print('%.4f %.1f' % (d['final_error'], d['seconds']))")
    line="$line $r |"
  done
  echo "$line"
done
