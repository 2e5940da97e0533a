"""The learned reward of a finished run, from its directory."""

from __future__ import annotations

import os

import numpy as np

from . import _native
from ._native import MAX_EPISODE_STEPS


def phase_of_step(t):
    """The phase psi = t / 1000 of the state reached after ``t`` steps (float32), the one
    the demos, the replay and the learned rewards use."""
    return np.asarray(t, dtype=np.float32) / np.float32(MAX_EPISODE_STEPS)


class LearnedReward:
    """The reward a ``contrairl-gpu train`` run learned (ConTraIRL, C-AIRL, TraIRL or SFM),
    loaded from its run directory's last checkpoint.

    ``reward(context, obs, next_obs, next_phase, terminated)`` gives the reward of ``n``
    transitions in any context of the run's table (``.contexts``), target contexts included:
    ``obs``, ``next_obs`` raw observations ``(n, obs_dim)``, ``next_phase`` the phase of
    ``next_obs`` (``phase_of_step(t + 1)``), ``terminated`` whether the episode terminated
    there. It is the model's reward as evaluation sees it; the run's SAC got ``.shift``
    more per step (``add_shift=True`` adds it).
    """

    def __init__(self, run_dir: str | os.PathLike, method: str | None = None):
        self._native = _native.LearnedReward(os.fspath(run_dir))
        if method is not None and method != self._native.method:
            raise ValueError(
                f"{os.fspath(run_dir)} is a {self._native.method} run, not {method}"
            )
        self.run_dir = os.fspath(run_dir)

    @property
    def method(self) -> str:
        return self._native.method

    @property
    def env(self) -> str:
        return self._native.env

    @property
    def epoch(self) -> int:
        return self._native.epoch

    @property
    def shift(self) -> float:
        return self._native.shift

    @property
    def obs_dim(self) -> int:
        return self._native.obs_dim

    @property
    def contexts(self) -> list[str]:
        return self._native.contexts

    @property
    def target_contexts(self) -> list[str]:
        return self._native.target_contexts

    def ensure_context(self, context: str) -> str:
        """``context`` when it is in the run's table, else ``KeyError`` listing the table."""
        if context not in self.contexts:
            raise KeyError(
                f"context {context!r} is not in the table of {self.run_dir} ({self.env}); its "
                f"contexts: {', '.join(self.contexts)}"
            )
        return context

    def reward(self, context, obs, next_obs, next_phase, terminated=None, add_shift=False):
        """``(n,)`` float32 rewards of the transitions ``obs -> next_obs`` in ``context``;
        one transition may be given as 1-D arrays and scalars (a 1-element array back)."""
        obs = np.atleast_2d(np.asarray(obs))
        next_obs = np.atleast_2d(np.asarray(next_obs))
        n = obs.shape[0]
        next_phase = np.broadcast_to(np.asarray(next_phase, dtype=np.float32), (n,))
        if terminated is None:
            terminated = np.zeros(n, dtype=bool)
        terminated = np.broadcast_to(np.asarray(terminated, dtype=bool), (n,))
        r = self._native.transitions(
            context,
            np.ascontiguousarray(obs),
            np.ascontiguousarray(next_obs),
            np.ascontiguousarray(next_phase),
            np.ascontiguousarray(terminated),
        )
        if add_shift and self.shift != 0.0:
            r = r + np.float32(self.shift)
        return r

    __call__ = reward

    def trajectory(self, context, obs, terminated=None, add_shift=False):
        """``(T,)`` rewards of one trajectory ``obs`` ``(T+1, obs_dim)`` from a reset: step
        ``t`` rewards ``obs[t] -> obs[t+1]`` at phase ``(t+1)/1000``; ``terminated``
        (default: the trajectory is shorter than the time limit) marks its last step."""
        obs = np.asarray(obs)
        steps = obs.shape[0] - 1
        if steps < 1:
            return np.zeros(0, dtype=np.float32)
        if terminated is None:
            terminated = steps < MAX_EPISODE_STEPS
        term = np.zeros(steps, dtype=bool)
        term[-1] = bool(terminated)
        return self.reward(
            context,
            obs[:-1],
            obs[1:],
            phase_of_step(np.arange(1, steps + 1)),
            term,
            add_shift=add_shift,
        )

    def __repr__(self) -> str:
        return (
            f"LearnedReward({self.run_dir!r}: {self.method} on {self.env}, epoch {self.epoch}, "
            f"{len(self.contexts)} contexts)"
        )
