#!/usr/bin/env bash
# Epochs per hour of `sweep --jobs J --threads T` on this machine: for each J×T given, starts J
# quick `train` runs at once with T threads each, waits for them, and prints each run's
# seconds per epoch (epochs 2 … N, the first epoch's random-action fill left out), its CPU
# share from `timings.csv` (CPU time / (wall × T): below 0.9 the machine was busy or
# oversubscribed) and the grid's epochs per hour, J × 3600 / mean seconds per epoch.
#
#   scripts/sweep-throughput.sh [ENV] [EPOCHS] [J×T ...]     (default: halfcheetah 4 1x2 2x1 2x2)
#
# Run it on a quiet machine (`uptime` is printed first); docs/performance.md has the table.
set -euo pipefail
cd "$(dirname "$0")/.."
env="${1:-halfcheetah}"
epochs="${2:-4}"
shift 2 || shift $#
combos=("$@")
[ ${#combos[@]} -gt 0 ] || combos=(1x2 2x1 2x2)
bin=target/release/contrairl-gpu
cargo build --release --quiet
root="target/sweep-throughput"
mkdir -p "$root"
lscpu | grep -m1 'Model name' || true
echo "cores: $(nproc)"
uptime
epoch_figures() { python3 scripts/epoch_figures.py "$1"; }
printf '| jobs × threads | s per epoch (each run) | CPU share (each run) | epochs per hour |\n'
printf '|---|---|---|---:|\n'
for combo in "${combos[@]}"; do
  jobs="${combo%x*}"
  threads="${combo#*x}"
  pids=()
  for j in $(seq 1 "$jobs"); do
    run="$root/$combo-$j"
    rm -rf "$run"
    "$bin" train --env "$env" --preset quick --epochs "$epochs" --threads "$threads" \
      --seed "$j" --out "$run" >"$run.log" 2>&1 &
    pids+=($!)
  done
  for p in "${pids[@]}"; do wait "$p"; done
  secs=()
  shares=()
  for j in $(seq 1 "$jobs"); do
    read -r s c <<<"$(epoch_figures "$root/$combo-$j")"
    secs+=("$s")
    shares+=("$c")
  done
  per_hour=$(python3 -c "import sys; s=[float(x) for x in sys.argv[2:]]; print(f'{int(sys.argv[1]) * 3600 / (sum(s) / len(s)):.0f}')" "$jobs" "${secs[@]}")
  printf '| %s × %s | %s | %s | %s |\n' "$jobs" "$threads" "${secs[*]}" "${shares[*]}" "$per_hour"
done
uptime
