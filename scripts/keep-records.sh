#!/usr/bin/env bash
# Copies the records of the finished runs of a sweep directory — run.toml, config.toml,
# metrics.jsonl, summary.md, timings.csv, probe.jsonl, provenance.jsonl; no checkpoints — to a folder kept in
# the repository (docs/experiments/records/<sweep>/), where `contrairl-gpu report` reads them
# like run directories. A run counts as finished when its metrics reach its configured
# epochs. Runs already kept are overwritten with the same files.
#
#   scripts/keep-records.sh runs/sweeps/hc-comparison docs/experiments/records/hc-comparison
set -euo pipefail
src="${1:?usage: keep-records.sh SWEEP_DIR DEST_DIR}"
dest="${2:?usage: keep-records.sh SWEEP_DIR DEST_DIR}"
[ -d "$src" ] || { echo "keep-records: $src: no such directory" >&2; exit 2; }
kept=0
for run in "$src"/*/; do
  run="${run%/}"
  [ -f "$run/run.toml" ] && [ -f "$run/metrics.jsonl" ] || continue
  configured=$(sed -n '/^\[run\]/,/^\[/s/^epochs *= *\([0-9]*\).*/\1/p' "$run/config.toml" | head -1)
  done_epochs=$(tail -1 "$run/metrics.jsonl" | sed -n 's/.*"epoch":\([0-9]*\).*/\1/p')
  [ -n "$configured" ] && [ "${done_epochs:-0}" = "$configured" ] || continue
  out="$dest/$(basename "$run")"
  mkdir -p "$out"
  for f in run.toml config.toml metrics.jsonl summary.md timings.csv probe.jsonl provenance.jsonl; do
    [ -f "$run/$f" ] && cp "$run/$f" "$out/$f"
  done
  kept=$((kept + 1))
done
echo "keep-records: $kept finished runs of $src in $dest"
