#!/usr/bin/env bash
# The CPU backend on its other GEMM paths, each a rebuild of the library and the tests, and so
# outside scripts/test.sh (which tests the default build, faer's GEMM): first the lints of
# the CBLAS GEMM code (`cargo clippy --lib --features mkl`, the only code a feature
# switches); then for `--features openblas` (Debian's libopenblas) and `--features mkl`
# (Intel MKL from its PyPI wheel),
#   - the GEMM unit tests (every library against a triple loop) and the rest of the CPU
#     backend's unit tests (`--lib engine::cpu`);
#   - every kernel against the f64 references, every backward against finite differences,
#     and whole networks, CPU against the WGSL kernels on the software adapter
#     (`--test suite` areas engine_kernels, engine_gradcheck, engine_nn);
#   - with MKL, the fastest library here, also bit-reproducibility across thread counts and
#     under load, kill -9 and resume (area reproducibility).
# Installs what is missing first (scripts/setup.sh). Run from anywhere; exits non-zero on
# any failure. Each build lands in the same target directory as the default one, under
# other fingerprints, so the default build is not rebuilt afterwards.
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TERM_COLOR="${CARGO_TERM_COLOR:-never}"
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-/tmp}"
scripts/setup.sh

start=$SECONDS
took() {
  local s=$((SECONDS - $1))
  printf '%dm %02ds' $((s / 60)) $((s % 60))
}

t=$SECONDS
echo "== cargo clippy --lib --features mkl -- -D warnings"
cargo clippy --lib --quiet --features mkl -- -D warnings
echo "== cargo clippy --features mkl ($(took $t))"

t=$SECONDS
echo "== cargo test --features openblas (GEMM, engine)"
cargo test --quiet --features openblas --lib engine::cpu
cargo test --quiet --features openblas --test suite -- engine_kernels:: engine_gradcheck:: engine_nn::
echo "== cargo test --features openblas ($(took $t))"

t=$SECONDS
echo "== cargo test --features mkl (GEMM, engine, reproducibility)"
cargo test --quiet --features mkl --lib engine::cpu
cargo test --quiet --features mkl --test suite -- engine_kernels:: engine_gradcheck:: engine_nn:: reproducibility::
echo "== cargo test --features mkl ($(took $t))"
echo "== all BLAS checks passed (total $(took $start))"
