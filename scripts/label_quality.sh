#!/usr/bin/env bash
# The inverse model's label-quality check on cube grasping: 20,000 play steps, 60 held-out human
# demos in the six variants the robot demos never show, the inverse model trained on the play, and
# the label-quality report (gripper accuracy, sign agreement per axis, trace PNGs).
#   scripts/label_quality.sh [out folder] [inverse-model steps] [config TOML or preset]
set -euo pipefail
OUT="${1:-runs/label_quality}"
STEPS="${2:-6000}"
CONFIG="${3:-cpu}"
cd "$(dirname "$0")/.."
cargo build -p handoff_cli
H="$PWD/target/debug/handoff"
case "$CONFIG" in paper|cpu) NET=(--preset "$CONFIG") ;; *) NET=(--config "$(realpath "$CONFIG")") ;; esac
mkdir -p "$OUT" && cd "$OUT"
[ -d play ] || "$H" collect --task cube_grasping --kind play --steps 20000 --seed 10 --out play
[ -d human ] || "$H" collect --task cube_grasping --embodiment human --kind demo --episodes 60 --seed 11 \
  --variants rainbow_floral,green_floral,blue_floral,orange_plate,green_plate,blue_plate --out human
[ -f idm/model.safetensors ] || "$H" train-idm "${NET[@]}" --data play --out idm --steps "$STEPS" --resume
"$H" label --idm idm --human human --out human_labeled --overwrite
