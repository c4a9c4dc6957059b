#!/usr/bin/env bash
# handoff (burn Flex, the features and allocator the `handoff` binary ships with) against the same
# networks in PyTorch, in one invocation: for each thread count and batch size, `rounds` rounds
# that alternate handoff and PyTorch. Prints two ratios: of each side's best round, and the geometric
# mean of the per-round ratios.
#   scripts/bench_train.sh [steps] [preset: paper|cpu|both] [rounds]
#   env: THREADS (default "1 2"), BATCHES (default "64 32": the bench batch and the presets' own),
#        PYTHON (a python3 with torch)
set -euo pipefail
cd "$(dirname "$0")/.."
STEPS="${1:-3}"
PRESET="${2:-both}"
ROUNDS="${3:-2}"
THREADS="${THREADS:-1 2}"
BATCHES="${BATCHES:-64 32}"
PYTHON="${PYTHON:-python3}"
out=$(mktemp -d)
if [ "$PRESET" = both ]; then BP=""; else BP="$PRESET"; fi
cargo bench --profile dev -p handoff_learn --bench train_speed --features mimalloc --no-run 2>/dev/null
"$PYTHON" -c "import torch; print('# torch', torch.__version__)"
for t in $THREADS; do
  for b in $BATCHES; do
    for r in $(seq "$ROUNDS"); do
      RAYON_NUM_THREADS="$t" BENCH_BATCH="$b" BENCH_STEPS="$STEPS" BENCH_PRESET="$BP" \
        cargo bench --profile dev -p handoff_learn --bench train_speed --features mimalloc 2>/dev/null \
        | awk -v t="$t" -v b="$b" -v r="$r" '$1 == "handoff" { print "handoff", "threads=" t, "batch=" b, $2, $3, $4, r, $NF }' \
        | tee -a "$out/all.txt"
      "$PYTHON" scripts/bench_torch.py --steps "$STEPS" --preset "$PRESET" --threads "$t" --batch "$b" \
        | awk -v t="$t" -v b="$b" -v r="$r" '$1 == "torch" { print "torch", "threads=" t, "batch=" b, $2, $3, $4, r, $NF }' \
        | tee -a "$out/all.txt"
    done
  done
done
echo "# ratio handoff / torch (train: samples/s, >1 = handoff faster; infer: latency, <1 = handoff faster):"
echo "# each side's best of $ROUNDS rounds, and the geometric mean of the $ROUNDS per-round ratios (each round runs"
echo "# handoff, then PyTorch, so a round's two runs see the machine alike)"
awk '
  {
    k = $2 " " $3 " " $4 " " $5 " " $6; r = $7; v = $NF
    lower = ($6 ~ /_ms$/)
    if ($1 == "handoff") { if (!(k in h) || (lower ? v < h[k] : v > h[k])) h[k] = v; hr[k, r] = v }
    else { if (!(k in tt) || (lower ? v < tt[k] : v > tt[k])) tt[k] = v; tr[k, r] = v }
    rounds[r] = 1
  }
  END {
    for (k in h) if (k in tt && tt[k] > 0) {
      n = 0; s = 0
      for (r in rounds) if ((k, r) in hr && (k, r) in tr && tr[k, r] > 0 && hr[k, r] > 0) {
        s += log(hr[k, r] / tr[k, r]); n++
      }
      printf "%-48s handoff %9.2f torch %9.2f ratio %.3f  per-round %.3f (%d)\n", k, h[k], tt[k], h[k] / tt[k], n ? exp(s / n) : 0, n
    }
  }
' "$out/all.txt" | sort
