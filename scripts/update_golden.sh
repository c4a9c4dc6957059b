#!/usr/bin/env bash
# Regenerates every golden file after an intended change, then shows what changed:
#   - crates/handoff_sim/tests/golden/*.png           (renders and masks)
#   - crates/handoff_learn/tests/golden/net_outputs.json (seeded network outputs)
# Review the diff before committing it.
set -euo pipefail
cd "$(dirname "$0")/.."
export HANDOFF_UPDATE_GOLDEN=1
cargo test -p handoff_sim --test golden
cargo test -p handoff_learn --test golden_outputs
git status --short -- crates/handoff_sim/tests/golden crates/handoff_learn/tests/golden
