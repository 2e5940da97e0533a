#!/usr/bin/env bash
# Installs what contrairl-gpu needs on Debian 12, idempotently: libclang (bindgen), Mesa's
# software Vulkan driver (lavapipe, for running the WGSL kernels without a GPU), Mesa's EGL and
# OpenGL driver (for `render`), OpenBLAS (`--features openblas`), the
# MuJoCo 3.17.0 library + headers from the official PyPI wheel and Intel MKL from its PyPI
# wheel (`--features mkl`; its service libraries only, no OpenMP: it runs sequential). Safe to
# run again.
set -euo pipefail

need_apt=()
dpkg -s libclang-dev >/dev/null 2>&1 || need_apt+=(libclang-dev)
dpkg -s mesa-vulkan-drivers >/dev/null 2>&1 || need_apt+=(mesa-vulkan-drivers)
dpkg -s libvulkan1 >/dev/null 2>&1 || need_apt+=(libvulkan1)
# `render`: MuJoCo's renderer on a headless EGL context (Mesa's llvmpipe where no GPU)
for p in libegl1 libegl-mesa0 libgl1-mesa-dri; do
  dpkg -s "$p" >/dev/null 2>&1 || need_apt+=("$p")
done
# `--features openblas`: the CPU backend's GEMM from OpenBLAS
dpkg -s libopenblas-dev >/dev/null 2>&1 || need_apt+=(libopenblas-dev)
if [ ${#need_apt[@]} -gt 0 ]; then
  echo "setup: installing ${need_apt[*]}"
  SUDO=""
  [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${need_apt[@]}" >/dev/null
fi

PY="${PYTHON:-python3}"
have_mj=$("$PY" -c "import importlib.metadata as m; print(m.version('mujoco'))" 2>/dev/null || true)
if [ "$have_mj" != "3.17.0" ]; then
  echo "setup: installing mujoco==3.17.0 (PyPI wheel: library + headers)"
  "$PY" -m pip install -q --disable-pip-version-check "mujoco==3.17.0"
fi

have_mkl=$("$PY" -c "import importlib.metadata as m; print(m.version('mkl'))" 2>/dev/null || true)
if [ "$have_mkl" != "2026.2.2" ]; then
  echo "setup: installing mkl==2026.2.2 (PyPI wheel, for --features mkl)"
  "$PY" -m pip install -q --disable-pip-version-check --no-deps "mkl==2026.2.2"
fi
