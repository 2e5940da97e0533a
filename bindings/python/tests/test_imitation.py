"""Demos to and from imitation's trajectory datasets (its HuggingFace schema, written with the
real `datasets` package): a shipped demo file round-trips bit for bit; trajectories without
rewards or cut short are refused with the reason."""

import numpy as np
import pytest

import contrairl
from conftest import REPO

datasets = pytest.importorskip("datasets")
CONTEXT = "swimmer/all-joints/backward"
SHIPPED = REPO / "assets/demos/swimmer/all-joints/backward.npz"


def test_a_shipped_demo_file_round_trips(tmp_path):
    saved = contrairl.export_imitation(SHIPPED, "swimmer", tmp_path / "trajectories")
    d = datasets.load_from_disk(saved)
    assert set(d.column_names) == {"obs", "acts", "infos", "terminal", "rews"}
    assert len(d) == 5 and len(d[0]["obs"]) == len(d[0]["acts"]) + 1 == 1001
    path = contrairl.import_imitation(saved, CONTEXT, tmp_path / "demos")
    a = contrairl.read_demos(SHIPPED, "swimmer")["trajectories"]
    b = contrairl.read_demos(path, "swimmer")["trajectories"]
    for ta, tb in zip(a, b, strict=True):
        for key in ("obs", "actions", "rewards"):
            assert np.array_equal(ta[key], tb[key]), key


def rows(n_obs, rews=True, terminal=True):
    obs = np.zeros((n_obs, 8), np.float32)
    r = {"obs": [obs], "acts": [np.zeros((n_obs - 1, 2), np.float32)],
         "infos": [["{}"] * (n_obs - 1)], "terminal": [terminal]}
    if rews:
        r["rews"] = [np.zeros(n_obs - 1)]
    return r


@pytest.mark.parametrize(
    "row, message",
    [
        (rows(1001, rews=False), "without rewards"),
        (rows(1001, terminal=False), "is a fragment"),
        (rows(51), "never terminates"),
    ],
)
def test_what_the_format_cannot_hold_is_refused(tmp_path, row, message):
    datasets.Dataset.from_dict(row).save_to_disk(str(tmp_path / "t"))
    with pytest.raises(ValueError, match=message):
        contrairl.import_imitation(tmp_path / "t", CONTEXT, tmp_path / "demos")
