#!/usr/bin/env bash
# The whole test suite, as CI runs it: installs what is missing (scripts/setup.sh), then
# formatting, lints, the docs, the tests and a Slurm sweep (scripts/slurm-test.sh). Run from anywhere; exits non-zero on any failure.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
export CARGO_TERM_COLOR="${CARGO_TERM_COLOR:-never}"
# Mesa's Vulkan loader complains on headless machines without it; harmless for compute.
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-/tmp}"
echo "== cargo fmt --check"
cargo fmt --all --check
echo "== cargo clippy --all-targets -- -D warnings"
cargo clippy --all-targets --quiet -- -D warnings
cargo clippy --all-targets --quiet --features mkl -- -D warnings
# the docs right after the lints: a broken intra-doc link fails in seconds, not after the tests
echo "== cargo doc"
RUSTDOCFLAGS="-D warnings" cargo doc --no-deps --quiet
echo "== cargo test"
cargo test --quiet
# the CPU backend on each BLAS GEMM path: its GEMM unit tests, the CPU-vs-GPU kernel and
# gradient tests, and (MKL, the fastest here) bit-reproducibility across threads and load
echo "== cargo test --features openblas (GEMM, engine)"
cargo test --quiet --features openblas --lib engine::cpu
cargo test --quiet --features openblas --test engine_kernels --test engine_gradcheck --test engine_nn
echo "== cargo test --features mkl (GEMM, engine, reproducibility)"
cargo test --quiet --features mkl --lib engine::cpu
cargo test --quiet --features mkl --test engine_kernels --test engine_gradcheck --test engine_nn --test reproducibility
echo "== sweep --slurm on a real single-node Slurm (scripts/slurm-test.sh)"
scripts/slurm-test.sh target/debug/contrairl-gpu
echo "== all checks passed"
