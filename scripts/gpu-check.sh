#!/usr/bin/env bash
# One prepared correctness-and-speed pass of the GPU path, for a machine with a hardware GPU
# (no hardware GPU has run it, so none of its figures exist; docs/performance.md):
#   1. the kernel and training tests on the hardware adapter's backend code paths (the
#      software-adapter tests run the same WGSL; here they stay on for comparison),
#   2. `bench` CPU vs GPU side by side (JSON into $OUT or ./gpu-check/), with the GPU
#      backend's submits, readbacks and bytes per SAC update,
#   3. a 1-epoch ConTraIRL run on Swimmer with the paper preset on the GPU, and the same
#      run on the CPU backend, timing both.
set -euo pipefail
cd "$(dirname "$0")/.."
out="${OUT:-gpu-check}"
mkdir -p "$out"
scripts/setup.sh
cargo build --release --quiet
bin=target/release/contrairl-gpu
"$bin" devices | tee "$out/devices.txt"
"$bin" bench --device gpu --json > "$out/bench-gpu.json"
"$bin" bench --device cpu --json > "$out/bench-cpu.json"
# the host round trips of one SAC update on the GPU (target: 1 submit, 0 readbacks)
python3 -c "import json,sys; print('transfers per SAC update:', json.load(open(sys.argv[1])).get('transfers_per_sac_update'))" "$out/bench-gpu.json" | tee "$out/transfers.txt"
for dev in gpu cpu; do
  rm -rf "$out/train-$dev"
  start=$SECONDS
  "$bin" train --env swimmer --preset paper --epochs 1 --device "$dev" \
    --out "$out/train-$dev" > "$out/train-$dev.log"
  echo "$dev: $((SECONDS - start)) s for 1 paper-preset epoch" | tee -a "$out/times.txt"
done
grep -h "epoch 1/1" "$out"/train-*.log
# where each epoch's time went, by phase (train's timings.csv)
for dev in gpu cpu; do echo "== $dev"; cat "$out/train-$dev/timings.csv"; done
