#!/usr/bin/env bash
# Interleaved A/B of `anf train` (the main job, one actor): training steps per second after the
# random phase, as the learner reports them (`learner_summary`: updates over the time from the
# first update to the last). A is BASE (a git revision, default main) built in its own worktree
# and target folder; B is this working tree. Each round runs every configuration A, B, B, A, so
# a drift of the machine's speed hits both sides alike; it prints every run's figure, then the
# medians and B/A per configuration.
#
#   bash scripts/ab-train.sh [BASE] [ROUNDS] [STEPS]
#
# Defaults: BASE main, 2 rounds, 3000 training steps after 1000 random ones.
set -euo pipefail
cd "$(dirname "$0")/.."
base=${1:-main}
rounds=${2:-2}
steps=${3:-3000}
random_steps=1000
work=target/ab
mkdir -p "$work"
export ANF_ASSETS="$PWD/assets"

# The worktree is kept between calls (moved to BASE), so an unchanged base is not rebuilt.
if [ -e "$work/base" ]; then
  git -C "$work/base" checkout -q --detach "$(git rev-parse "$base")"
else
  git worktree add --detach "$work/base" "$base" > /dev/null
fi
echo "A = $base ($(git -C "$work/base" rev-parse --short HEAD)); B = this working tree ($(git rev-parse --short HEAD)$(git diff --quiet || echo ', with changes'))"
CARGO_TARGET_DIR="$PWD/$work/base-target" cargo build --release -q --manifest-path "$work/base/Cargo.toml" -p launcher -p learner -p actor
cargo build --release -q -p launcher -p learner -p actor
a_bin="$PWD/$work/base-target/release/anf"
b_bin="$PWD/target/release/anf"

configs=(
  "HalfCheetah-v3 SAC 0"
  "HalfCheetah-v3 SAC 0.9"
  "HalfCheetah-v3 ANF-SAC 0.9"
  "HalfCheetah-v3 ANF-SAC 0.98"
  "Humanoid-v3 ANF-SAC 0.9"
)
results="$work/results.txt"
: > "$results"
for round in $(seq 1 "$rounds"); do
  for config in "${configs[@]}"; do
    read -r task algorithm noise <<< "$config"
    for side in A B B A; do
      bin=$a_bin
      [ "$side" = B ] && bin=$b_bin
      dir=$(mktemp -d /tmp/ab-train.XXXXXX)
      if ! "$bin" train --task "$task" --algorithm "$algorithm" --noise-fraction "$noise" \
        --random-steps "$random_steps" --steps "$steps" --eval-every "$steps" --eval-episodes 1 \
        --run-dir "$dir/run" > "$dir/out.txt" 2>&1; then
        echo "run failed: $side $config (see $dir)" >&2
        exit 1
      fi
      rate=$(python3 -c '
import json, sys
for line in open(sys.argv[1]):
    if "learner_summary" in line:
        s = json.loads(line[line.index("{"):])
        print("%.1f" % (s["this_process"]["updates"] / s["seconds"]))
' "$dir/run/logs/learner.log")
      printf '%s %-15s %-8s %-5s %s %s %s\n' "$(date -u +%T)" "$task" "$algorithm" "$noise" "round$round" "$side" "$rate" | tee -a "$results"
      rm -rf "$dir"
    done
  done
done

python3 - "$results" <<'EOF'
import statistics, sys
from collections import defaultdict
rates = defaultdict(lambda: {"A": [], "B": []})
for line in open(sys.argv[1]):
    _, task, algorithm, noise, _, side, rate = line.split()
    rates[(task, algorithm, noise)][side].append(float(rate))
print()
print("| task | algorithm | n_f | A steps/s (median) | B steps/s (median) | B/A |")
print("|---|---|---|---|---|---|")
for (task, algorithm, noise), r in rates.items():
    a, b = statistics.median(r["A"]), statistics.median(r["B"])
    print(f"| {task} | {algorithm} | {noise} | {a:.1f} | {b:.1f} | {b / a:.2f} |")
EOF
