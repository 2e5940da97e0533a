#!/usr/bin/env bash
# Times `quick` epochs of this checkout against an older commit, both built here, in A/B pairs
# run one after the other on the same machine (old, HEAD, old, HEAD, …), and prints the median
# ratio with its spread over the pairs and each run's CPU share (the target: a quick epoch
# ≥ 2× faster than 729b3e6's; docs/performance.md).
#
#   scripts/epoch-vs-commit.sh [COMMIT] [ENV] [EPOCHS] [PAIRS]   # defaults: 729b3e6 halfcheetah 4 3
#
# The old commit is checked out into target/epoch-vs/<commit> (a git worktree) and built with
# its own target directory; each binary trains ENV at the quick preset for EPOCHS epochs on 2
# threads (RAYON_NUM_THREADS; old commits have no --threads), from its own tree (its own
# assets and oracles). A run's figure is the mean wall time of epochs 2.. (the first also fills
# the replay) from its metrics.jsonl (`wall_s`); its CPU share, CPU time / (wall × threads)
# over those epochs, from its timings.csv (builds before the CPU clock write none: n/a).
# Pairs run back to back, so a slow spell of the machine hits both sides of a pair; a CPU
# share below 0.9 says the machine was not quiet. Extra cargo flags (e.g. --features mkl) go
# in CARGO_FLAGS and apply to this checkout only.
set -euo pipefail
cd "$(dirname "$0")/.."
old="${1:-729b3e6}"
env="${2:-halfcheetah}"
epochs="${3:-4}"
pairs="${4:-3}"
root="target/epoch-vs"
mkdir -p "$root"
tree="$root/$old"
if [ ! -d "$tree" ]; then
  git worktree add --detach "$tree" "$old" >/dev/null
fi
# the checkout lies under this workspace's root (whose `members` include "."): an empty
# [workspace] table makes it a workspace of its own, or cargo refuses to build it
grep -q '^\[workspace\]' "$tree/Cargo.toml" || printf '\n[workspace]\n' >> "$tree/Cargo.toml"
echo "== building $old"
(cd "$tree" && cargo build --release --quiet)
echo "== building HEAD ${CARGO_FLAGS:-}"
# shellcheck disable=SC2086
cargo build --release --quiet ${CARGO_FLAGS:-}
uptime
# prints "<s per epoch> <cpu share or n/a>" of a run directory
epoch_figures() { python3 scripts/epoch_figures.py "$1"; }
results="$root/pairs-$env.txt"
: > "$results"
for pair in $(seq 1 "$pairs"); do
  for who in old head; do
    dir="$PWD"
    [ "$who" = old ] && dir="$PWD/$tree"
    run="$PWD/$root/run-$who-$env"
    rm -rf "$run"
    (cd "$dir" && RAYON_NUM_THREADS=2 target/release/contrairl-gpu train --env "$env" \
      --preset quick --epochs "$epochs" --out "$run" >/dev/null)
    read -r secs share <<<"$(epoch_figures "$run")"
    printf 'pair %s\t%s\t%s s per epoch\tCPU share %s\n' "$pair" "$who" "$secs" "$share" | tee -a "$results"
  done
done
python3 - "$results" "$old" "$env" <<'PY'
import statistics, sys
rows = [l.split("\t") for l in open(sys.argv[1])]
old = [float(r[2].split()[0]) for r in rows if r[1] == "old"]
head = [float(r[2].split()[0]) for r in rows if r[1] == "head"]
ratios = sorted(o / h for o, h in zip(old, head))
print(f"HEAD is {statistics.median(ratios):.2f}x the speed of {sys.argv[2]} on {sys.argv[3]} "
      f"(median of {len(ratios)} pairs; range {ratios[0]:.2f}–{ratios[-1]:.2f})")
PY
