#!/usr/bin/env bash
# The replay ratio's promise, measured as a user sees it: `anf train` on HalfCheetah SAC n_f 0.9
# with 2 actors at R = 1 and at R = 1/4, interleaved A, B, B, A per round so that a drift of the
# machine's speed hits both alike. Each run makes the same number of updates; its env steps/s,
# updates/s and policy lag come from metrics.csv, from the end of its first block to its last row
# on the learner's clock. Prints every run, then the medians and the ratios R 1/4 : R 1.
#
#   bash scripts/replay-ratio-rates.sh [ROUNDS] [UPDATES] [ACTORS] [RATIO]
#
# Defaults: 3 rounds, 10000 updates per run after 5000 random steps, 2 actors, R 1/4.
set -euo pipefail
cd "$(dirname "$0")/.."
rounds=${1:-3}
updates=${2:-10000}
actors=${3:-2}
ratio=${4:-1/4}
export ANF_ASSETS="$PWD/assets"
cargo build --release -q -p launcher -p learner -p actor
bin="$PWD/target/release/anf"
results=$(mktemp /tmp/replay-ratio-rates.XXXXXX)
for round in $(seq 1 "$rounds"); do
  for r in 1 "$ratio" "$ratio" 1; do
    steps=$(python3 -c "from fractions import Fraction as F; import math; print(math.ceil($updates / F('$r')))")
    dir=$(mktemp -d /tmp/replay-ratio-run.XXXXXX)
    if ! "$bin" train --task HalfCheetah-v3 --algorithm SAC --noise-fraction 0.9 --actors "$actors" \
      --replay-ratio "$r" --random-steps 5000 --steps "$steps" --eval-every "$steps" --eval-episodes 1 \
      --run-dir "$dir/run" > "$dir/out.txt" 2>&1; then
      echo "run failed: R $r (see $dir)" >&2
      exit 1
    fi
    python3 - "$dir/run/metrics.csv" "$round" "$r" >> "$results" <<'PY'
import csv, sys
rows = list(csv.DictReader(open(sys.argv[1])))
first, last = rows[0], rows[-1]
seconds = float(last["wall_seconds"]) - float(first["wall_seconds"])
env = (int(last["env_step"]) - int(first["env_step"])) / seconds
updates = (int(last["update"]) - int(first["update"])) / seconds
lag = sum(float(r["policy_lag"]) for r in rows[1:]) / (len(rows) - 1)
print(f"{sys.argv[2]} {sys.argv[3]} {env:.1f} {updates:.1f} {lag:.1f}")
PY
    tail -1 "$results" | awk '{printf "round %s  R %-5s env steps/s %8s  updates/s %7s  policy lag %6s\n", $1, $2, $3, $4, $5}'
    rm -rf "$dir"
  done
done
python3 - "$results" "$ratio" <<'PY'
import statistics, sys
runs = [line.split() for line in open(sys.argv[1])]
def median(r, column):
    return statistics.median(float(x[column]) for x in runs if x[1] == r)
ratio = sys.argv[2]
for r in ["1", ratio]:
    print(f"median R {r:5}: env steps/s {median(r, 2):.1f}, updates/s {median(r, 3):.1f}, policy lag {median(r, 4):.1f}")
print(f"R {ratio} : R 1  env steps/s x{median(ratio, 2) / median('1', 2):.2f}, updates/s x{median(ratio, 3) / median('1', 3):.2f}")
PY
rm -f "$results"
