#!/usr/bin/env bash
# The main job: installs what is missing (scripts/setup.sh), builds contrairl-gpu in release
# mode and trains ConTraIRL on HalfCheetah from the shipped demos with the embedded default
# preset (`quick` on a CPU, `paper` when a hardware GPU is present) for 20 epochs — the protocol
# of the shipped oracle, so the table is oracle-normalised — then prints the target-context
# table (HalfCheetah is where the quick preset shows transfer; docs/results.md). Run again
# without arguments, it continues (or just re-prints) the default run directory. Extra
# arguments go to `train`, e.g. `scripts/run.sh --epochs 5 --out runs/try`.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
cargo build --release --quiet
bin=target/release/contrairl-gpu
if [ $# -eq 0 ]; then
  # the directory `train` picks by default for this preset and seed
  if "$bin" devices 2>/dev/null | grep -q -- "--device auto → wgpu"; then preset=paper; else preset=quick; fi
  default="runs/halfcheetah-$preset-seed0"
  if [ -f "$default/run.toml" ]; then
    exec "$bin" train --resume "$default"
  fi
fi
exec "$bin" train --env halfcheetah --demos assets/demos/halfcheetah --epochs 20 "$@"
