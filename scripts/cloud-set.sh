#!/usr/bin/env bash
# Makes the paper set's problems again from synthetic point clouds: for seed i in FIRST..FIRST+COUNT-1,
# `ssdf scene generate --seed i`, a cloud of its surfaces (`ssdf scene sample-cloud`, 1 cm spacing,
# NOISE m of per-point noise, seed i), then `ssdf scene from-cloud` with the problem's noise-free
# obstacles, start and goal. Writes OUT/gen/problem_i.json, OUT/clouds/scan_i.ply and
# OUT/problems/problem_i.json (the last benchmarked with `ssdf bench --set dir --problems OUT/problems`).
# Usage: scripts/cloud-set.sh OUT [FIRST=0] [COUNT=50] [NOISE=0.002]   (needs python3 for the JSON fields)
set -euo pipefail
out=$1; first=${2:-0}; count=${3:-50}; noise=${4:-0.002}
ssdf=${SSDF:-target/release/ssdf}
mkdir -p "$out/gen" "$out/clouds" "$out/problems"
for ((i = first; i < first + count; i++)); do
  n=$(printf %04d "$i")
  g="$out/gen/problem_$n.json"
  "$ssdf" scene generate --seed "$i" --out "$g" 2>/dev/null
  "$ssdf" scene sample-cloud "$g" --out "$out/clouds/scan_$n.ply" --noise "$noise" --seed "$i" 2>/dev/null
  start=$(python3 -c "import json,sys;print(','.join(map(repr,json.load(open(sys.argv[1]))['start'])))" "$g")
  goal=$(python3 -c "import json,sys;print(','.join(map(repr,json.load(open(sys.argv[1]))['goal'])))" "$g")
  "$ssdf" scene from-cloud --cloud "$out/clouds/scan_$n.ply" --noise-free "$g" --start "$start" --goal "$goal" \
    --name "cloud-$n" --out "$out/problems/problem_$n.json" 2>&1 | head -1
done
