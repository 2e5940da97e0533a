"""Every run writes a TensorBoard log that TensorBoard's own reader reads: each metrics row's
numbers as scalars, and a resumed run holds each step once."""

import json
import shutil
import subprocess

import numpy as np
import pytest

from conftest import binary

event_accumulator = pytest.importorskip("tensorboard.backend.event_processing.event_accumulator")


def train(*args, cwd):
    subprocess.run([str(binary()), "train", "--device", "cpu", "--threads", "1", *args],
                   check=True, capture_output=True, cwd=cwd)


def scalars(run):
    acc = event_accumulator.EventAccumulator(str(run / "tensorboard"), size_guidance={"scalars": 0})
    acc.Reload()
    return {tag: [(e.step, e.value) for e in acc.Scalars(tag)] for tag in acc.Tags()["scalars"]}


def test_the_log_holds_the_metrics_and_a_resume_adds_no_duplicate(tiny_runs, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(tiny_runs["c-airl"], run)
    assert [s for s, _ in scalars(run)["ground_truth_return/swimmer/joint-1/forward"]] == [1, 2]
    train("--resume", str(run), "--epochs", "3", cwd=tmp_path)
    logged = scalars(run)
    rows = [json.loads(l) for l in (run / "metrics.jsonl").read_text().splitlines()]
    contexts = {r["context"] for r in rows}
    assert len(contexts) == 6 and {r["epoch"] for r in rows} == {1, 2, 3}
    for r in rows:
        for column in ("ground_truth_return", "learned_return", "loss_total", "env_steps", "loss_disc_expert"):
            series = logged[f"{column}/{r['context']}"]
            assert [s for s, _ in series] == [1, 2, 3], (column, r["context"])
            value = dict(series)[r["epoch"]]
            assert value == np.float32(r[column]), (column, r["context"], r["epoch"])
