#!/usr/bin/env bash
# The Python package's tests (bindings/python): a virtual environment under the target
# folder with the package's test dependencies, the package built in place by maturin in the
# dev profile (it reuses the artifacts of `cargo test`), then pytest. The tests train tiny
# runs with the `contrairl-gpu` binary: $1, default target/debug/contrairl-gpu.
# Run from anywhere; exits non-zero on any failure.
set -euo pipefail
cd "$(dirname "$0")/.."
target="${CARGO_TARGET_DIR:-target}"
bin="$(realpath "${1:-$target/debug/contrairl-gpu}")"
venv="$target/py-venv"
PY="${PYTHON:-python3}"
if [ ! -x "$venv/bin/python" ]; then
  "$PY" -m venv "$venv"
fi
"$venv/bin/python" -m pip install -q --disable-pip-version-check \
  "maturin>=1.7,<2" "pytest>=7" "numpy>=1.24" "mujoco==3.17.0" "gymnasium[mujoco]>=1.0" \
  "onnx>=1.14" "onnxruntime>=1.16" "minari[hdf5]>=0.5" "tensorboard>=2.14" "datasets>=2.14"
# maturin's own output (and pip's, installing the package's dependencies) goes to a log,
# printed only when the build fails
log="$target/maturin-develop.log"
if ! (
  cd bindings/python
  VIRTUAL_ENV="$(realpath "../../$venv")" PATH="$(realpath "../../$venv")/bin:$PATH" \
    maturin develop --quiet
) >"$log" 2>&1; then
  cat "$log"
  echo "test-python: maturin develop failed (log above, kept in $log)" >&2
  exit 1
fi
CONTRAIRL_GPU_BIN="$bin" "$venv/bin/python" -m pytest -q bindings/python/tests
