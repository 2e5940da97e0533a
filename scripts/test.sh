#!/usr/bin/env bash
# The whole test suite, as CI runs it: installs what is missing (scripts/setup.sh), then
# formatting, lints, the docs, the tests, the Python package's tests (scripts/test-python.sh)
# and a Slurm sweep (scripts/slurm-test.sh), printing
# each stage's wall time and the total. Run from anywhere; exits non-zero on any failure.
# The CPU backend's other GEMM libraries (OpenBLAS, MKL) are a rebuild each: scripts/test-blas.sh.
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TERM_COLOR="${CARGO_TERM_COLOR:-never}"
# Mesa's Vulkan loader complains on headless machines without it; harmless for compute.
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-/tmp}"
target="${CARGO_TARGET_DIR:-target}"
# A first build (a fresh clone, CI) gains nothing from incremental caches and pays for
# writing them; a rebuild after an edit keeps them.
[ -d "$target/debug" ] || export CARGO_INCREMENTAL="${CARGO_INCREMENTAL:-0}"

start=$SECONDS
stage_name=""
stage_start=0
done_stages=()
# closes the running stage, printing its wall time
end_stage() {
  if [ -n "$stage_name" ]; then
    local s=$((SECONDS - stage_start))
    local line
    line="$(printf '== %s (%dm %02ds)' "$stage_name" $((s / 60)) $((s % 60)))"
    echo "$line"
    done_stages+=("$line")
  fi
  stage_name=""
}
# `stage NAME`: the stage before ends, NAME begins
stage() {
  end_stage
  stage_name="$1"
  stage_start=$SECONDS
  echo "== $1"
}
summary() {
  local rc=$?
  local failed="$stage_name"
  end_stage
  local s=$((SECONDS - start))
  echo "== stage times:"
  for l in "${done_stages[@]}"; do echo "  ${l#== }"; done
  if [ $rc -eq 0 ]; then
    printf '== all checks passed (total %dm %02ds)\n' $((s / 60)) $((s % 60))
  else
    printf '== FAILED in %s (exit %d, total %dm %02ds)\n' "$failed" $rc $((s / 60)) $((s % 60))
  fi
}
trap summary EXIT

stage "set-up (scripts/setup.sh)"
scripts/setup.sh
stage "cargo fmt --check"
cargo fmt --all --check
# every target on the default build (the BLAS features' GEMM code is linted by
# scripts/test-blas.sh, which builds it)
stage "cargo clippy --workspace --all-targets -- -D warnings"
cargo clippy --workspace --all-targets --quiet -- -D warnings
# the docs right after the lints: a broken intra-doc link fails in seconds, not after the tests
stage "cargo doc"
RUSTDOCFLAGS="-D warnings" cargo doc --no-deps --quiet
# the library's unit tests, the one integration-test binary (tests/suite) and the doc tests
stage "cargo test"
cargo test --quiet
# the Python package over the library (bindings/python): built in place, then pytest
stage "python package (scripts/test-python.sh)"
scripts/test-python.sh "$target/debug/contrairl-gpu"
stage "sweep --slurm on a real single-node Slurm (scripts/slurm-test.sh)"
scripts/slurm-test.sh "$target/debug/contrairl-gpu"
end_stage
