#!/usr/bin/env bash
# How the paper's method degrades as the simulated person demonstrates less like the robot
# expert: for each style gap (0 = the person moves exactly as the scripted expert, 1 = the full
# human style, the default), collect the human demos, label them with one inverse model, train
# the policy on robot demos + those labeled demos, and evaluate it in every variant.
#
#   scripts/style_gap_study.sh OUT IDM ROBOT_DEMOS BC_CONFIG [GAPS] [TRIALS]
#
# e.g. on the quick experiment's cube-grasping stages:
#   scripts/style_gap_study.sh /tmp/gap experiments/quick/idm/cube_grasping/masked \
#       experiments/quick/data/cube_grasping/robot_demos configs/bc/cpu.toml "0 0.5 1" 20
#
# Writes OUT/gap_<g>/{human,labeled,labeled_report,bc,bc/eval} and OUT/summary.md (success per
# variant and gap, label slopes). Two gaps run side by side (one per core).
set -euo pipefail

out=${1:?usage: $0 OUT IDM ROBOT_DEMOS BC_CONFIG [GAPS] [TRIALS]}
idm=${2:?inverse-model run folder}
robot=${3:?robot demos dataset}
bc_config=${4:?BC training config}
gaps=${5:-0 0.5 1}
trials=${6:-20}
task=cube_grasping
human_variants=rainbow_floral,green_floral,blue_floral,orange_plate,green_plate,blue_plate
per_variant=10
seed=7

cd "$(dirname "$0")/.."
cargo build --quiet
handoff=$PWD/target/debug/handoff
mkdir -p "$out"

one_gap() {
    local gap=$1 dir=$out/gap_$1
    mkdir -p "$dir"
    local episodes=$((per_variant * $(echo "$human_variants" | tr ',' '\n' | wc -l)))
    "$handoff" collect --task "$task" --variants "$human_variants" --embodiment human \
        --kind demo --episodes "$episodes" --seed "$seed" --style-gap "$gap" \
        --out "$dir/human" --overwrite > "$dir/collect.log"
    "$handoff" label --idm "$idm" --human "$dir/human" --out "$dir/labeled" --overwrite \
        > "$dir/label.log"
    "$handoff" train-bc --config "$bc_config" --data "$robot,$dir/labeled" --out "$dir/bc" \
        --overwrite > "$dir/train.log" 2>&1
    "$handoff" eval --policy "$dir/bc" --task "$task" --trials "$trials" --overwrite \
        > "$dir/eval.log"
}

set -- $gaps
while [ $# -gt 0 ]; do
    one_gap "$1" &
    if [ $# -gt 1 ]; then one_gap "$2" & shift; fi
    shift
    wait
done

{
    echo "# Style-gap study ($task, $trials trials per variant)"
    echo
    echo "Inverse model: \`$idm\`; robot demos: \`$robot\`; BC config: \`$bc_config\`."
    echo
    for gap in $gaps; do
        echo "## style gap $gap"
        echo
        echo '```'
        grep -v '^rollouts' "$out/gap_$gap/eval.log" | sed '/^$/d'
        grep -h -i 'slope\|gripper accuracy' "$out/gap_$gap/label.log" || true
        grep -h 'demos succeeded\|success' "$out/gap_$gap/collect.log" | head -n 3 || true
        echo '```'
        echo
    done
} > "$out/summary.md"
cat "$out/summary.md"
