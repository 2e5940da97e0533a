#!/usr/bin/env bash
# The SAC update of this engine beside its PyTorch peers, back to back and on the same
# threads: `contrairl-gpu bench --device cpu --only sac` (12 HalfCheetah agents, the quick and
# the paper sizes, with the CPU's measured peak), then scripts/torch_sac_update.py (the same
# update in PyTorch as one batched ensemble and as 12 per-agent loops, SB3's way), then one
# table: ms per update, GFLOP/s (the same GEMM count), the fraction of the engine's measured
# sustained GEMM peak, and each peer's time over the engine's.
#
#   scripts/peer-bench.sh                 # quick and paper sizes
#   scripts/peer-bench.sh --quick         # the quick sizes only
#   scripts/peer-bench.sh --with-sb3      # then scripts/sac-vs-sb3.sh (Stable-Baselines3 itself)
#
# THREADS (default 2) threads for both; SB3_VENV (default target/sb3-venv) the virtualenv with
# torch (made on first use, torch from PyPI). Time on a quiet machine: a busy one makes
# PyTorch's OpenMP threads wait on each other (2-thread updates 40× slower under load), and the
# engine's rows say their CPU share.
set -euo pipefail
cd "$(dirname "$0")/.."
THREADS="${THREADS:-2}"
VENV="${SB3_VENV:-target/sb3-venv}"
quick="" sb3=""
for a in "$@"; do
  case "$a" in
    --quick) quick="--quick" ;;
    --with-sb3) sb3=1 ;;
    *) echo "peer-bench: unknown argument $a (want --quick, --with-sb3)" >&2; exit 2 ;;
  esac
done
if [ ! -x "$VENV/bin/python" ] || ! "$VENV/bin/python" -c "import torch" 2>/dev/null; then
  echo "peer-bench: making a virtualenv with torch in $VENV"
  python3 -m venv "$VENV"
  "$VENV/bin/pip" install -q --disable-pip-version-check "torch==2.5.1"
fi
uptime
cargo build --release --quiet --bin contrairl-gpu
ours=$(RAYON_NUM_THREADS="$THREADS" target/release/contrairl-gpu bench --device cpu --only sac $quick --json)
peers=$(OMP_NUM_THREADS="$THREADS" "$VENV/bin/python" scripts/torch_sac_update.py --threads "$THREADS" $quick)
python3 - "$ours" "$peers" <<'PY'
import json, sys
ours, peers = json.loads(sys.argv[1]), json.loads(sys.argv[2])
peak = ours["peak"]
threads = f"{peak['threads']} thread" + ("s" if peak["threads"] != 1 else "")
print(f"\n{peak['cpu_model']}, {peak['simd']}, {threads}; sustained peak: "
      f"{peak['gemm_lib']} GEMM {peak['gemm_n']}² {peak['gemm_all']:.1f} GFLOP/s "
      f"(torch {peers['torch']} matmul 2048²: {peers['matmul_2048_gflops']:.1f})")
print("\n| update | ms per update | GFLOP/s | of peak | × engine's time | CPU share |")
print("|---|---:|---:|---:|---:|---:|")
for c in ours["cases"]:
    preset = c["case"].split("(")[1].rstrip(")")
    ms = c["ms_per_call"]
    share = f"{100 * c['cpu_share']:.0f}%" if c.get("cpu_share") is not None else "n/a"
    print(f"| engine, {preset} ({c['size']}) | {ms:.2f} | {c['rate']:.1f} | "
          f"{100 * c['rate'] / peak['gemm_all']:.0f}% | 1.00 | {share} |")
    for p in (p for p in peers["cases"] if p["preset"] == preset):
        print(f"| torch {p['way']}, {preset} | {p['ms_per_update']:.2f} | {p['gflops']:.1f} | "
              f"{100 * p['gflops'] / peak['gemm_all']:.0f}% | {p['ms_per_update'] / ms:.2f} | |")
PY
if [ -n "$sb3" ]; then
  THREADS="$THREADS" SB3_VENV="$VENV" scripts/sac-vs-sb3.sh
fi
