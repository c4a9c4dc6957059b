#!/usr/bin/env bash
# How the paper's method degrades as the simulated person demonstrates less like the robot
# expert: for each style gap (0 = the person moves exactly as the scripted expert, 1 = the full
# human style, the default), collect the cube-grasping human demos (10 per background the robot
# demos never show), label them with one inverse model, train the policy on robot demos + those
# labeled demos once per BC seed, and evaluate every policy in every variant.
#
#   scripts/style_gap_study.sh OUT IDM ROBOT_DEMOS BC_CONFIG [GAPS] [SEEDS] [TRIALS]
#
# e.g. on the quick experiment's cube-grasping stages:
#   scripts/style_gap_study.sh /tmp/gap experiments/quick/idm/cube_grasping/masked \
#       experiments/quick/data/cube_grasping/robot_demos configs/bc/cpu.toml "0 0.5 1" "0 1 2" 20
#
# Writes OUT/gap_<g>/{human,labeled,labeled_report,bc_seed<s>} and OUT/summary.md: success on
# the white table (the robot demos' own) and out of distribution per gap and seed, and the
# labels' slopes on the truth. Two jobs run side by side (one per core).
set -euo pipefail

out=${1:?usage: $0 OUT IDM ROBOT_DEMOS BC_CONFIG [GAPS] [SEEDS] [TRIALS]}
idm=$(realpath "${2:?inverse-model run folder}")
robot=$(realpath "${3:?robot demos dataset}")
bc_config=$(realpath "${4:?BC training config}")
gaps=${5:-0 0.5 1}
seeds=${6:-0 1 2}
trials=${7:-20}
task=cube_grasping
human_variants=rainbow_floral,green_floral,blue_floral,orange_plate,green_plate,blue_plate
per_variant=10
data_seed=7

mkdir -p "$out"
out=$(realpath "$out")
cd "$(dirname "$0")/.."
cargo build --quiet
handoff=$PWD/target/debug/handoff
variants=$(echo "$human_variants" | tr ',' '\n' | wc -l)

data() {
    local dir=$out/gap_$1
    mkdir -p "$dir"
    "$handoff" collect --task "$task" --variants "$human_variants" --embodiment human \
        --kind demo --episodes $((per_variant * variants)) --seed "$data_seed" --style-gap "$1" \
        --out "$dir/human" --overwrite > "$dir/collect.log"
    "$handoff" label --idm "$idm" --human "$dir/human" --out "$dir/labeled" --overwrite \
        > "$dir/label.log"
}

policy() {
    local dir=$out/gap_$1 run=$out/gap_$1/bc_seed$2
    sed "s/^seed = .*/seed = $2/" "$bc_config" > "$dir/bc_seed$2.toml"
    "$handoff" train-bc --config "$dir/bc_seed$2.toml" --data "$robot,$dir/labeled" --out "$run" \
        --overwrite > "$run.train.log" 2>&1
    "$handoff" eval --policy "$run" --task "$task" --trials "$trials" --overwrite > "$run.eval.log"
}

# Runs "$@" as jobs, two at a time.
two_at_a_time() {
    local running=0
    for job in "$@"; do
        eval "$job" &
        running=$((running + 1))
        if [ "$running" -eq 2 ]; then wait -n; running=$((running - 1)); fi
    done
    wait
}

jobs=()
for gap in $gaps; do jobs+=("data $gap"); done
two_at_a_time "${jobs[@]}"
jobs=()
for gap in $gaps; do for seed in $seeds; do jobs+=("policy $gap $seed"); done; done
two_at_a_time "${jobs[@]}"

# "white OOD-mean" of one eval log (its table: `variant  mean ± se`).
rates() {
    awk '$2 ~ /^[0-9.]+$/ && $3 == "±" && $1 != "all" {
        if ($1 == "white") w = $2; else { s += $2; n++ } }
        END { printf "%.1f %.1f", w, s / n }' "$1"
}

{
    echo "# Style-gap study ($task, $trials trials per variant, BC seeds: $seeds)"
    echo
    echo "Inverse model \`$idm\`; robot demos \`$robot\`; BC config \`$bc_config\`;"
    echo "$per_variant human demos per background (seed $data_seed) at each gap."
    echo
    echo "| style gap | label slopes (x, y, z) | white, per seed | out of distribution, per seed | white, mean | out of distribution, mean |"
    echo "|---|---|---|---|---|---|"
    for gap in $gaps; do
        slopes=$(grep -o 'slope of labels on truth [0-9.-]*' "$out/gap_$gap/label.log" \
            | awk '{print $NF}' | paste -sd, -)
        whites=() oods=()
        for seed in $seeds; do
            read -r w o <<< "$(rates "$out/gap_$gap/bc_seed$seed.eval.log")"
            whites+=("$w") oods+=("$o")
        done
        mean() { printf '%s\n' "$@" | awk '{ s += $1 } END { printf "%.1f", s / NR }'; }
        echo "| $gap | $slopes | ${whites[*]} | ${oods[*]} | $(mean "${whites[@]}") | $(mean "${oods[@]}") |"
    done
} > "$out/summary.md"
cat "$out/summary.md"
