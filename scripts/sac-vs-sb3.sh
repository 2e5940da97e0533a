#!/usr/bin/env bash
# One paper-size SAC update (batch 1024, [256, 256], HalfCheetah sizes) of this engine's CPU
# backend against Stable-Baselines3 SAC on the same cores, in one sitting: the criterion
# bench `cargo bench --bench sac` (every GEMM library the build links, M = 1 and 12), then
# SB3 (PyTorch CPU, in its own virtualenv, made on first use), then the ratios.
#
#   scripts/sac-vs-sb3.sh                      # faer only
#   scripts/sac-vs-sb3.sh --features mkl       # faer and MKL side by side
#
# SB3_VENV (default target/sb3-venv) is where the virtualenv lives; THREADS (default 2).
set -euo pipefail
cd "$(dirname "$0")/.."
VENV="${SB3_VENV:-target/sb3-venv}"
THREADS="${THREADS:-2}"
if [ ! -x "$VENV/bin/python" ] || ! "$VENV/bin/python" -c "import stable_baselines3, gymnasium, torch" 2>/dev/null; then
  echo "sac-vs-sb3: making the SB3 virtualenv in $VENV (torch from PyPI, stable-baselines3, gymnasium[mujoco]; ≈ 3 GB)"
  python3 -m venv "$VENV"
  "$VENV/bin/pip" install -q --disable-pip-version-check "torch==2.5.1" stable-baselines3 "gymnasium[mujoco]"
fi
echo "== this engine: cargo bench --bench sac $* (RAYON_NUM_THREADS=$THREADS)"
rm -rf "target/criterion/sac update"
RAYON_NUM_THREADS="$THREADS" cargo bench --quiet --bench sac "$@" >/dev/null
echo "== Stable-Baselines3 SAC, $THREADS torch threads"
sb3=$(OMP_NUM_THREADS="$THREADS" "$VENV/bin/python" scripts/sb3_sac_timing.py --threads "$THREADS")
echo "$sb3"
python3 - "$sb3" <<'PY'
import glob, json, os, sys
sb3 = json.loads(sys.argv[1])
print(f"\n| case | ms per batched update | updates/s per context | x SB3 ({sb3['updates_per_s']:.1f}/s) |")
print("|---|---:|---:|---:|")
for est in sorted(glob.glob("target/criterion/sac update/*/new/estimates.json")):
    bench = json.load(open(os.path.join(os.path.dirname(est), "benchmark.json")))
    name = bench["function_id"]
    m = int(name.rsplit("M=", 1)[1])
    ms = json.load(open(est))["median"]["point_estimate"] / 1e6
    per_ctx = m / (ms / 1e3)
    print(f"| {name} | {ms:.2f} | {per_ctx:.1f} | {per_ctx / sb3['updates_per_s']:.2f} |")
PY
