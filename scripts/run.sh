#!/usr/bin/env bash
# The main job: installs what is missing (scripts/setup.sh), builds contrairl-gpu in release
# mode and runs it. For now that is a rollout of every Swimmer context with a random policy;
# once training lands (issue [4/4]) it becomes `contrairl-gpu train`.
# Extra arguments go to the rollout, e.g. `scripts/run.sh --episodes 10`.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
cargo build --release --quiet
bin=target/release/contrairl-gpu
"$bin" envs --env swimmer
for ctx in $("$bin" envs --env swimmer | awk '/^    [0-9]+ +swimmer\//{print $2}'); do
  "$bin" rollout --env swimmer --context "$ctx" --policy random --episodes 3 "$@"
done
