#!/usr/bin/env bash
# The main job: installs what is missing (scripts/setup.sh), builds contrairl-gpu in release
# mode and trains ConTraIRL on Swimmer from the shipped demos with the embedded default preset
# (`quick` on a CPU, `paper` when a hardware GPU is present), then prints the target-context
# table. Extra arguments go to `train`, e.g. `scripts/run.sh --epochs 5 --out runs/try`.
# An interrupted run continues with `target/release/contrairl-gpu train --resume <run dir>`.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
cargo build --release --quiet
exec target/release/contrairl-gpu train --env swimmer --demos assets/demos/swimmer "$@"
