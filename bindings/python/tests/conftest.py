"""Shared fixtures: the repository, the `contrairl-gpu` binary, and tiny trained runs of
each method on the shipped Swimmer demos (seconds each), made once per test session."""

from __future__ import annotations

import os
import pathlib
import subprocess

import pytest

REPO = pathlib.Path(__file__).resolve().parents[3]
METHODS = ["contrairl", "c-airl", "trairl", "sfm"]

# the integration tests' tiny run (tests/suite/common.rs): 2 epochs, one evaluation
# episode, a [16, 16] SAC with 20 updates per epoch
TINY = """[run]
epochs = 2
eval_episodes = 1
[encoder]
batch = 96
updates_per_epoch = 4
[policy]
updates_per_epoch = 20
learning_starts = 40
batch_size = 32
hidden = [16, 16]
"""


def binary() -> pathlib.Path:
    """`CONTRAIRL_GPU_BIN`, else the debug build the Rust tests use."""
    path = pathlib.Path(os.environ.get("CONTRAIRL_GPU_BIN", REPO / "target/debug/contrairl-gpu")).resolve()
    if not path.is_file():
        raise FileNotFoundError(
            f"{path}: no contrairl-gpu binary; build it with `cargo build --bin contrairl-gpu` "
            "or point CONTRAIRL_GPU_BIN at one"
        )
    return path


@pytest.fixture(scope="session")
def tiny_runs(tmp_path_factory) -> dict[str, pathlib.Path]:
    """A finished tiny Swimmer run of every method (trained side by side, one thread each):
    method -> run directory."""
    root = tmp_path_factory.mktemp("runs")
    config = root / "tiny.toml"
    config.write_text(TINY)
    started = {}
    for method in METHODS:
        out = root / method
        command = [
            str(binary()), "train",
            "--env", "swimmer",
            "--demos", str(REPO / "assets/demos/swimmer"),
            "--method", method,
            "--config", str(config),
            "--device", "cpu",
            "--threads", "1",
            "--out", str(out),
        ]
        log = open(root / f"{method}.log", "wb")
        started[method] = (out, log, subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT, cwd=root))
    for method, (out, log, process) in started.items():
        code = process.wait()
        log.close()
        if code != 0:
            raise RuntimeError(
                f"the tiny {method} run failed (exit {code}):\n{(root / f'{method}.log').read_text()}"
            )
    return {method: out for method, (out, _, _) in started.items()}
