"""Demos to and from imitation's trajectory datasets.

imitation (``imitation.data.serialize.save``) stores trajectories as a HuggingFace dataset on
disk, one row per trajectory: ``obs`` (T + 1 observations), ``acts`` (T actions), ``infos``
(T jsonpickled dicts), ``terminal`` (the trajectory is a whole episode) and, for
``TrajectoryWithRew``, ``rews`` (T rewards). ``import_imitation`` turns one into the demo file
of a context; ``export_imitation`` writes a demo file in that schema, which
``imitation.data.serialize.load`` reads back. imitation itself is not needed (its 1.x
releases pin Gymnasium 0.29, without the v5 envs); the ``datasets`` package is
(``pip install datasets``).
"""

from __future__ import annotations

import os

import numpy as np

from . import _native
from ._native import MAX_EPISODE_STEPS


def _datasets():
    try:
        import datasets
    except ImportError as e:  # pragma: no cover - the message is the point
        raise ImportError("imitation's format needs the datasets package: pip install datasets") from e
    return datasets


def import_imitation(path: str | os.PathLike, context: str, out_dir: str | os.PathLike) -> str:
    """Writes the trajectories saved by imitation at ``path`` as the demo file of ``context``
    under ``out_dir``; the path written. Each must be a whole episode with rewards
    (``TrajectoryWithRew``, ``terminal`` true); one shorter than the 1000-step limit is read
    as terminated (imitation does not tell termination from truncation)."""
    dataset = _datasets().load_from_disk(os.fspath(path))
    if "rews" not in dataset.column_names:
        raise ValueError(
            f"{os.fspath(path)}: trajectories without rewards (imitation's Trajectory); the demo "
            "format keeps the ground-truth rewards: save TrajectoryWithRew"
        )
    env = context.split("/")[0]
    trajectories = []
    for k, row in enumerate(dataset):
        if not row["terminal"]:
            raise ValueError(
                f"trajectory {k} is a fragment (terminal = False): the demo format holds whole episodes"
            )
        obs = np.asarray(row["obs"], dtype=np.float32)
        steps = obs.shape[0] - 1
        trajectories.append(
            (
                obs,
                np.asarray(row["acts"], dtype=np.float32),
                np.asarray(row["rews"], dtype=np.float64),
                steps < MAX_EPISODE_STEPS,
            )
        )
    return _native.write_demos(os.fspath(out_dir), env, context, trajectories)


def export_imitation(demo_file: str | os.PathLike, env: str, path: str | os.PathLike) -> str:
    """Writes a demo file as imitation's trajectory dataset (``TrajectoryWithRew`` rows,
    empty infos) at ``path``; the path."""
    datasets = _datasets()
    demos = _native.read_demos(os.fspath(demo_file), env)
    rows = {"obs": [], "acts": [], "infos": [], "terminal": [], "rews": []}
    for t in demos["trajectories"]:
        steps = len(t["rewards"])
        rows["obs"].append(t["obs"])
        rows["acts"].append(t["actions"])
        rows["infos"].append(["{}"] * steps)  # jsonpickle's encoding of an empty dict
        rows["terminal"].append(True)
        rows["rews"].append(t["rewards"])
    path = os.fspath(path)
    datasets.Dataset.from_dict(rows).save_to_disk(path)
    return path
