#!/usr/bin/env bash
# Makes the focus paths of the paper-architecture model's task focus (models/fetch-paper/MODEL_CARD.md): COUNT
# tabletop problems from seed SEED on (disjoint from the paper set's seeds 0..49) and the
# exact-geometry planner's path for each (`ssdf plan --model oracle`), whose waypoints and
# candidates `ssdf dataset --focus-configs OUT/paths/*.json` then draws configurations around.
#
# Usage: scripts/focus-paths.sh OUT_DIR [SEED=1000] [COUNT=300]   (≈ 10 min on 2 cores)
set -euo pipefail
out=${1:?usage: scripts/focus-paths.sh OUT_DIR [SEED] [COUNT]}
seed=${2:-1000}
count=${3:-300}
ssdf=${SSDF:-./target/release/ssdf}
mkdir -p "$out/problems" "$out/paths"
"$ssdf" scene generate --seed "$seed" --count "$count" --out "$out/problems"
for f in "$out"/problems/*.json; do
    # An unsolved plan still writes its partial path, which is kept: it is where a planner went.
    "$ssdf" plan --problem "$f" --model oracle --out "$out/paths/$(basename "$f")" || true
done
