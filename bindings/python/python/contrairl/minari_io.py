"""Demos to and from Minari datasets.

- ``import_minari(dataset, context, out_dir)``: the episodes of a Minari dataset (an id in
  the local Minari store, or a loaded ``MinariDataset``) as the demo file of ``context`` in
  the demo directory ``out_dir`` (``<dynamics>/<goal>.npz``, the file ``train --demos`` reads),
  checked by the library's loader.
- ``export_minari(demo_file, env, dataset_id)``: a demo file (e.g. a shipped one) as a Minari
  dataset in the local store, with the context's Gymnasium id as its env.

Minari episodes hold N + 1 observations, N actions, rewards, terminations and truncations,
the same layout as a demo trajectory. Needs ``pip install 'minari[hdf5]'``.
"""

from __future__ import annotations

import os

import numpy as np

from . import _native
from .gymnasium_envs import env_id


def _minari():
    try:
        import minari
    except ImportError as e:  # pragma: no cover - the message is the point
        raise ImportError("Minari import/export needs minari: pip install 'minari[hdf5]'") from e
    return minari


def import_minari(dataset, context: str, out_dir: str | os.PathLike, episodes=None) -> str:
    """Writes the episodes of ``dataset`` (all, or the indices in ``episodes``) as the demo
    file of ``context`` under ``out_dir``; the path written. Each episode must be whole: it
    ends by termination or at the 1000-step time limit (``ValueError`` otherwise, as for any
    shape, dtype or non-finite value the library refuses)."""
    minari = _minari()
    if isinstance(dataset, str):
        dataset = minari.load_dataset(dataset)
    env = context.split("/")[0]
    trajectories = []
    for ep in dataset.iterate_episodes(episodes):
        obs = np.asarray(ep.observations)
        if obs.dtype == object or obs.ndim != 2:
            raise ValueError(
                f"episode {ep.id}: observations must be a flat Box (an (N+1, obs_dim) array); "
                f"got {type(ep.observations).__name__} of shape {getattr(obs, 'shape', None)}"
            )
        terminated = bool(np.asarray(ep.terminations)[-1]) if len(ep.terminations) else False
        trajectories.append(
            (
                np.ascontiguousarray(obs, dtype=np.float32),
                np.ascontiguousarray(np.asarray(ep.actions), dtype=np.float32),
                np.ascontiguousarray(np.asarray(ep.rewards), dtype=np.float64),
                terminated,
            )
        )
    return _native.write_demos(os.fspath(out_dir), env, context, trajectories)


def read_demos(path: str | os.PathLike, env: str) -> dict:
    """A demo file as a dict: ``context``, ``split`` and ``trajectories`` (each ``obs``
    ``(T+1, obs_dim)``, ``actions``, ``rewards``, ``terminated``), checked by the library."""
    return _native.read_demos(os.fspath(path), env)


def export_minari(demo_file: str | os.PathLike, env: str, dataset_id: str, **metadata):
    """Writes a demo file as the Minari dataset ``dataset_id`` (e.g.
    ``contrairl/halfcheetah-back-leg-run-forward/expert-v0``) in the local store and returns
    it; ``metadata`` goes to ``minari.create_dataset_from_buffers`` (``author``,
    ``description``, ...). The dataset's env is the context's Gymnasium id."""
    minari = _minari()
    from minari.data_collector import EpisodeBuffer

    demos = read_demos(demo_file, env)
    buffers = []
    for k, t in enumerate(demos["trajectories"]):
        steps = len(t["rewards"])
        terminations = np.zeros(steps, dtype=bool)
        truncations = np.zeros(steps, dtype=bool)
        if t["terminated"]:
            terminations[-1] = True
        else:
            truncations[-1] = True
        buffers.append(
            EpisodeBuffer(
                id=k,
                observations=t["obs"],
                actions=t["actions"],
                rewards=list(t["rewards"]),
                terminations=list(terminations),
                truncations=list(truncations),
            )
        )
    metadata.setdefault("algorithm_name", "contrairl-gpu expert")
    metadata.setdefault(
        "description", f"expert demonstrations of the contrairl-gpu context {demos['context']}"
    )
    return minari.create_dataset_from_buffers(
        dataset_id=dataset_id,
        buffer=buffers,
        env=env_id(demos["context"]),
        **metadata,
    )
