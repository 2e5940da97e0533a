#!/usr/bin/env bash
# Times `quick` epochs of this checkout against an older commit, both built here and run one
# after the other on the same machine (the aim: ≥ 2× faster than 92bdb81).
#
#   scripts/epoch-vs-commit.sh [COMMIT] [ENV] [EPOCHS]     # defaults: 92bdb81 halfcheetah 4
#
# The old commit is checked out into target/epoch-vs/<commit> (a git worktree) and built with
# its own target directory; each binary trains ENV at the quick preset for EPOCHS epochs on 2
# threads (RAYON_NUM_THREADS; the old commit has no --threads), from its own tree (its own
# assets and oracles), and the mean wall time of epochs 2.. (the first also fills the replay) is read
# from each run's metrics.jsonl (`wall_s`). Extra cargo flags (e.g. --features mkl) go in
# CARGO_FLAGS and apply to this checkout only.
set -euo pipefail
cd "$(dirname "$0")/.."
old="${1:-92bdb81}"
env="${2:-halfcheetah}"
epochs="${3:-4}"
root="target/epoch-vs"
mkdir -p "$root"
tree="$root/$old"
if [ ! -d "$tree" ]; then
  git worktree add --detach "$tree" "$old" >/dev/null
fi
echo "== building $old"
(cd "$tree" && cargo build --release --quiet)
echo "== building HEAD ${CARGO_FLAGS:-}"
# shellcheck disable=SC2086
cargo build --release --quiet ${CARGO_FLAGS:-}
mean_epoch() {
  python3 - "$1" <<'PY'
import json, sys
wall = {}
for line in open(sys.argv[1] + "/metrics.jsonl"):
    r = json.loads(line)
    wall[r["epoch"]] = r["wall_s"]
e = sorted(wall)
print(f"{(wall[e[-1]] - wall[e[0]]) / (len(e) - 1):.2f}")
PY
}
for who in old head; do
  dir="$PWD"
  [ "$who" = old ] && dir="$PWD/$tree"
  run="$PWD/$root/run-$who-$env"
  rm -rf "$run"
  (cd "$dir" && RAYON_NUM_THREADS=2 target/release/contrairl-gpu train --env "$env" \
    --preset quick --epochs "$epochs" --out "$run" >/dev/null)
  printf '%s\t%s s per epoch\n' "$who" "$(mean_epoch "$run")" | tee "$root/$who-$env.txt"
done
python3 -c "import sys; o, h = (float(open(f).read().split()[1]) for f in sys.argv[1:]); print(f'HEAD is {o / h:.2f}x the speed of $old on $env')" "$root/old-$env.txt" "$root/head-$env.txt"
