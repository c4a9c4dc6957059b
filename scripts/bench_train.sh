#!/usr/bin/env bash
# Runs the handoff (burn Flex) and PyTorch training benchmarks in turn on this machine and prints
# the ratio handoff / PyTorch for each network and preset.
#   scripts/bench_train.sh [steps] [preset: paper|cpu|both]
set -euo pipefail
cd "$(dirname "$0")/.."
STEPS="${1:-3}"
PRESET="${2:-both}"
PYTHON="${PYTHON:-python3}"
out=$(mktemp -d)
if [ "$PRESET" = both ]; then BP=""; else BP="$PRESET"; fi
BENCH_STEPS="$STEPS" BENCH_PRESET="$BP" cargo bench --profile dev -p handoff_learn --bench train_speed --features mimalloc 2>/dev/null | tee "$out/handoff.txt"
"$PYTHON" scripts/bench_torch.py --steps "$STEPS" --preset "$PRESET" | tee "$out/torch.txt"
echo "# ratio handoff / torch (train: samples/s ratio, >1 = handoff faster; infer: latency ratio, >1 = handoff slower)"
awk '
  FNR == NR && $1 == "handoff" { h[$2" "$3" "$4] = $NF; next }
  $1 == "torch" { t[$2" "$3" "$4] = $NF }
  END { for (k in h) if (k in t && t[k] > 0) printf "%-28s handoff %10.2f torch %10.2f ratio %.3f\n", k, h[k], t[k], h[k] / t[k] }
' "$out/handoff.txt" "$out/torch.txt" | sort
