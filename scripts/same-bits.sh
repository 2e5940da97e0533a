#!/usr/bin/env bash
# Do two builds train the same? A 2-epoch Swimmer run of every method (the tests' tiny config,
# one thread, the CPU backend) with each binary; `metrics.csv` (every column but `wall_s`),
# `probe.jsonl` and `checkpoints/reward.safetensors` must be byte-identical. For refactors:
#
#   scripts/same-bits.sh OLD_BINARY NEW_BINARY [OUT_DIR]     # OUT_DIR default: a temp dir
#
# Exits non-zero when any method differs or a run fails.
set -euo pipefail
cd "$(dirname "$0")/.."
[ $# -ge 2 ] || { echo "usage: scripts/same-bits.sh OLD_BINARY NEW_BINARY [OUT_DIR]" >&2; exit 2; }
old=$1 new=$2
out=${3:-$(mktemp -d)}
mkdir -p "$out"
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-/tmp}"
cat > "$out/tiny.toml" <<'TOML'
[run]
eval_episodes = 1
[encoder]
batch = 96
updates_per_epoch = 4
[policy]
updates_per_epoch = 20
learning_starts = 40
batch_size = 32
hidden = [16, 16]
TOML
status=0
for m in contrairl c-airl trairl sfm; do
  for which in old new; do
    bin=$old
    [ "$which" = new ] && bin=$new
    d="$out/$which-$m"
    rm -rf "$d"
    if ! "$bin" train --env swimmer --demos assets/demos/swimmer --method "$m" \
      --config "$out/tiny.toml" --epochs 2 --threads 1 --device cpu --out "$d" \
      --oracle-cache "$out/oracle-$which" > "$d.log" 2>&1; then
      echo "$m: the $which binary failed (see $d.log)"
      status=1
      continue 2
    fi
  done
  col=$(head -1 "$out/old-$m/metrics.csv" | tr ',' '\n' | grep -n '^wall_s$' | cut -d: -f1)
  same=yes
  cmp -s <(cut -d, -f"$col" --complement "$out/old-$m/metrics.csv") \
    <(cut -d, -f"$col" --complement "$out/new-$m/metrics.csv") || same=no
  for f in probe.jsonl checkpoints/reward.safetensors; do
    cmp -s "$out/old-$m/$f" "$out/new-$m/$f" || same=no
  done
  if [ $same = yes ]; then
    echo "$m: the same bits (metrics but wall_s, probe, reward checkpoint)"
  else
    echo "$m: DIFFERENT bits ($out/old-$m vs $out/new-$m)"
    status=1
  fi
done
exit $status
